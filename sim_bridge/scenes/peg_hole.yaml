# peg_hole: the H7/h7 peg-hole insertion testbed of thesis Table 5.1 (section 5.4), robot side.
#
# The robot reproduces the insertion skill learned by remote lead-through teaching: the peg is
# held in the gripper (the payload below) above a hole block on the table, and the skill model
# turns the F/T wrench into corrective velocities. demonstration.yaml is the human side, with
# the same block. Format: docs/scenes.md. Units: SI (metres, radians, kg, N).
#
# CLEARANCE. Thesis Table 5.1: hole diameter 25.400 +0.003/-0 mm (H7), peg 25.400 +0/-0.030 mm
# (h7), both aluminium T6101: 0 to 33 micrometres of diametral play. Here the hole is at the foot
# of its band, 25.400 mm, and the peg at the foot of its own, 25.370 mm: 0.030 mm of play, 15
# micrometres a side. The emulator resolves it: a cylinder meets the hole block through exact
# contacts (sim_bridge/src/cylinder_contact.hpp), and the tool's contacts are springs of 5e6 N/m
# (2 micrometres at a 10 N push, 10 at 50 N). A peg 30 mm deep can tilt by 0.03/30 rad, about
# 0.06 degrees, before it jams. peg_hole_loose.yaml is the same cell with the hole earlier scenes
# had, 0.5 mm of play.
#
# Frames: world = base_link, table top at z = 0.
name: peg_hole
description: H7/h7 peg-hole insertion (thesis Table 5.1), 0.030 mm diametral clearance; the peg is the robot's payload.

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
peg_hole: {pose: {position: [0.45, 0.0, 0.040]}, diameter: 0.025400, depth: 0.035}

objects:
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  # The hole block: aluminium (T6101), 66 mm across and 40 mm high on the table, the hole 35 mm
  # deep from its top face at z = 0.040; the object frame is the entrance centre, z up.
  # CHOSEN: a 1 mm x 45 deg chamfer round the entrance (C1, a machined hole's usual edge break;
  # Table 5.1 gives the diameters only). It takes what the robot's placing leaves: a start up to
  # 0.2 mm off plus the gears' sag under the arm's weight, 0.4 mm at the tip, which the motor
  # encoders do not see. Without it (chamfer: 0) a peg pushed from a start off the axis by more
  # than the 15 micrometres of play rests on the entrance face.
  - name: hole_block
    shape: {hole: {diameter: 0.025400, depth: 0.035, outer_diameter: 0.066, height: 0.040, chamfer: 0.001}}
    pose: {position: [0.45, 0.0, 0.040]}
    friction: 0.5
    color: [0.78, 0.79, 0.81]
