# cylinders_scenario_3: obstacle scenario III, beside, of thesis Table 4.1 (section 4.4).
#
# The lead-through collision-avoidance experiment of chapter 4: the operator guides the robot by
# its handle while the filter of (4.11)-(4.13) keeps the links away from one cylinder of 70 mm
# diameter, a vertical pillar beside the robot, on its left (+y), in the way of the upper arm and
# elbow when the operator swings the arm round (Fig. 4.8).
# The experiment used known geometry, not a camera, so the cylinder is marked obstacle: true
# (published on OBSTACLES as known geometry) and the scene has no cameras.
#
# Table 4.1 gives the two circle centres of the cylinder's end faces, in mm, in the robot base
# frame:  (230, 430, -330) and (230, 430, 670).
# FRAME: the thesis's base frame is FANUC's world frame, whose origin is on the joint-1 axis at the
# height of joint 2, 330 mm above the mounting face (our base_link, z = 0 on the table top).
# That reading puts scenario III's lower end (z = -330) on the table and I's bar above it; read
# as base_link, III would start 330 mm inside the table and I would sink 22 mm into it.
# So z(base_link) = z(thesis) + 0.330 m, and the centres here are
#   (0.230, 0.430, 0.000) and (0.230, 0.430, 1.000)  (m, base_link).
# A scene file describes a cylinder by its centre and orientation (pose) and its half_length
# along the object's z: the centre is the midpoint of the two circle centres, the axis is
# vertical (the object's z), and half_length = half the distance between the
# circle centres = 0.5 m. It stands on the table: its lower end is exactly the table top.
#
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N).
name: cylinders_scenario_3
description: Thesis Table 4.1 scenario III, beside; one 70 mm cylinder of known geometry for lead-through collision avoidance.

robot:
  # Home: upper arm vertical, forearm horizontal, tool pointing down; TCP at (0.47, 0, 0.559).
  initial_joints: [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]

objects:
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  - name: cylinder
    shape: {cylinder: {radius: 0.035, half_length: 0.5}}
    pose: {position: [0.230, 0.430, 0.500]}
    obstacle: true
    friction: 0.3
    color: [0.85, 0.85, 0.80]
