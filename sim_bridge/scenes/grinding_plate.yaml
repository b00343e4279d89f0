# grinding_plate: the surface-grinding testbed of thesis section 5.4 ("Grinding Scenario"), robot side.
#
# The demonstrator moved a grinder over a flat workpiece, pressing hard only at two regions and
# gliding over the rest with a small force; the skill model maps the tool's pose on the plate to
# the pressing force (Fig. 5.13), and the robot reproduces it under force control. As in the
# thesis, where an aluminium plate stood in for the grinder for safety, the tool is an aluminium
# pad, not a spinning wheel.
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: world = base_link, table
# top at z = 0.
#
# THE TWO PRESS REGIONS (where demonstrations push hard, Fig. 5.13a; its force profile is sliced
# along the plate's diagonal, so both lie on that diagonal). CHOSEN centres and radii, in the
# plate frame (origin at the plate's centre, x along its 300 mm side):
#   region A: (-0.075, -0.050), radius 0.03  -> world (0.425, -0.050, 0.010)
#   region B: ( 0.075,  0.050), radius 0.03  -> world (0.575,  0.050, 0.010)
# Suggested for scripted demonstrations: ~20 N inside the regions, ~3 N elsewhere on the plate.
name: grinding_plate
description: Aluminium plate for the grinding skill (thesis 5.4); an aluminium pad as the robot's tool; press regions A (0.425,-0.05) and B (0.575,0.05).

robot:
  # TCP pointing straight down at (0.5, 0, 0.065): the pad's face 20 mm above the plate's centre.
  initial_joints: [0.0, 0.6278, -0.5543, 0.0, -0.3887, 0.0]

# The tool: an aluminium pad Ø60 x 10 mm on a short shank held by the gripper. In the TCP frame
# the pad's centre is 30 mm out (its face at z = 0.035). Mass 0.15 kg (pad 0.076 kg, shank and
# clamp the rest); com and inertia come from the pad's shape (the shank's share is neglected).
payload:
  mass: 0.15
  shape: {cylinder: {radius: 0.030, half_length: 0.005}}
  shape_pose: {position: [0.0, 0.0, 0.030]}

objects:
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  # The workpiece: a 300 x 200 x 10 mm aluminium plate clamped to the table (static), its top
  # face at z = 0.010. Aluminium on aluminium: friction 0.5.
  - name: plate
    shape: {box: {size: [0.30, 0.20, 0.010]}}
    pose: {position: [0.50, 0.0, 0.005]}
    friction: 0.5
    color: [0.78, 0.79, 0.81]
