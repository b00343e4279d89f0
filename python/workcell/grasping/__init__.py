"""workcell.grasping: grasp transfer by non-rigid registration (thesis chapter 6), transport-free.

One place for carrying the grasps demonstrated on one source object per category over to new
objects of that category; the perception process, the executed grasp trials and
`tools/workcell grasp` are built on it. The modules (objects, cpd, templates, transfer, classify,
quality, orientation) and the method: docs/grasping.md.

Import from the modules (`from workcell.grasping.cpd import NonRigidCpd`); the package itself
imports nothing, so that each module with a command line runs as `python -m` cleanly.
"""
