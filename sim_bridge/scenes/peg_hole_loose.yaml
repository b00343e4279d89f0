# peg_hole_loose: the peg-hole insertion testbed of thesis Table 5.1 (section 5.4) with a loose hole.
#
# The robot reproduces the insertion skill learned by remote lead-through teaching: the peg is
# held in the gripper (the payload below) above a hole block on the table, and the skill model
# turns the F/T wrench into corrective velocities. demonstration.yaml is the human side, with
# the same block. Format: docs/scenes.md. Units: SI (metres, radians, kg, N).
#
# CLEARANCE. Thesis Table 5.1: hole diameter 25.400 +0.003/-0 mm (H7), peg 25.400 +0/-0.030 mm
# (h7): 0 to 33 micrometres of diametral play; peg_hole.yaml has that fit. This scene keeps the
# peg, 25.370 mm, and widens the hole to 25.885 mm: 0.515 mm of play, about the quarter
# millimetre a side the emulator needed before its contacts with a hole were exact, for
# comparisons with the figures taken then. Contacts as in peg_hole.yaml.
#
# Frames: world = base_link, table top at z = 0.
name: peg_hole_loose
description: The peg-hole cell with 0.5 mm diametral clearance (0.25 mm a side), the hole of earlier scenes; the peg is the robot's payload.

robot:
  # TCP pointing straight down at (0.45, 0, 0.135): the peg's tip 30 mm above the hole entrance.
  initial_joints: [0.0, 0.4012, -0.6807, 0.0, -0.4889, 0.0]

# The peg: aluminium, 25.370 x 80 mm, gripped 15 mm from its top, its axis on the TCP's z.
# In the TCP frame it spans z = -0.015 .. 0.065 (tip at 0.065). Mass = 2700 kg/m^3 x volume;
# com and inertia (a uniform solid cylinder) follow from the shape.
payload:
  mass: 0.1092
  shape: {cylinder: {radius: 0.012685, half_length: 0.040}}
  shape_pose: {position: [0.0, 0.0, 0.025]}

physics:
  # More solver iterations than the default 10 for the peg's simultaneous wall contacts.
  solver_iterations: 60

# The hole as the task defines it (what trials are judged against, on SIM_TRUTH): the entrance
# centre, the axis up; the block below realises it.
peg_hole: {pose: {position: [0.45, 0.0, 0.040]}, diameter: 0.025885, depth: 0.035}

objects:
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  # The hole block: aluminium (T6101), 66 mm across and 40 mm high on the table, the hole 35 mm
  # deep from its top face at z = 0.040; the object frame is the entrance centre, z up.
  - name: hole_block
    shape: {hole: {diameter: 0.025885, depth: 0.035, outer_diameter: 0.066, height: 0.040, chamfer: 0.001}}
    pose: {position: [0.45, 0.0, 0.040]}
    friction: 0.5
    color: [0.78, 0.79, 0.81]
