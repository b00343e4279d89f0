"""workcell.grasping: grasp transfer by non-rigid registration (thesis chapter 6).

Transport-free and testable on arrays; the perception process (PCL), the executed grasps in the
emulator and `tools/workcell grasp` are built on it.

    objects      procedural objects of the six categories of Fig. 6.5 (cup, pliers, wrench, cable
                 adapter, toy manipulator, toy humanoid): source objects, test sets, OBJ meshes,
                 the clouds a camera sees of them
    cpd          coherent point drift (6.3)-(6.13): NonRigidCpd (E-step in C++, workcell._kernels),
                 RigidCpd, AffineCpd, the low-rank kernel
    templates    grasp templates (a source cloud and its grasps) and the YAML template library
    transfer     pose transfer (6.14)-(6.16): positions through T, orientations through grad T and
                 the SVD projection onto SO(3)
    classify     classification by the dissimilarity of the warped templates (6.17)-(6.19)
    quality      the isotropy index (6.20) with contacts from the line search along the grasp axis
    orientation  the orientation search (6.21): turns about the grasp axis, IK and collisions

Import from the modules (`from workcell.grasping.cpd import NonRigidCpd`); the package itself
imports nothing, so that each module with a command line runs as `python -m` cleanly.

docs/grasping.md describes the method and the figures.
"""
