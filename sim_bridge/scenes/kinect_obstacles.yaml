# kinect_obstacles: the motion-planning experiment of thesis section 7.4 (Fig. 7.7).
#
# A Kinect watches the table, where a pink and a black obstacle stand in the way of the robot's
# reference path; perception must find them in the Kinect's depth and colour images and publish
# them on OBSTACLES, and the CFS / FRMP planner plans around them (Fig. 7.10). So the obstacles
# are NOT marked obstacle: true (that would hand their geometry to the planner) and are static.
# The colours are what perception segments on: pink (1.0, 0.41, 0.71), black (0.05, 0.05, 0.05).
# Sizes and places are CHOSEN (the thesis gives none): both in front of the robot, within reach,
# left (+y) and right (-y) of the x axis, tall enough to block a straight path at tool height.
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: world = base_link, table
# top at z = 0, floor at z = -0.75.
name: kinect_obstacles
description: Pink box and black cylinder on the table for Kinect-based obstacle detection and CFS/FRMP planning (thesis 7.4).

robot:
  # Home: upper arm vertical, forearm horizontal, tool pointing down; TCP at (0.47, 0, 0.559).
  initial_joints: [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]

objects:
  - name: floor
    shape: {plane: {}}
    pose: {position: [0.0, 0.0, -0.75]}
    color: [0.35, 0.35, 0.38]
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  # 100 x 100 x 300 mm, standing on the table.
  - name: pink_obstacle
    shape: {box: {size: [0.10, 0.10, 0.30]}}
    pose: {position: [0.50, 0.25, 0.15]}
    color: [1.0, 0.41, 0.71]
  # Ø100 x 300 mm, standing on the table.
  - name: black_obstacle
    shape: {cylinder: {radius: 0.05, length: 0.30}}
    pose: {position: [0.50, -0.25, 0.15]}
    color: [0.05, 0.05, 0.05]

cameras:
  # On a tripod at the front right of the table, 1.1 m above it, aimed at the middle of the
  # workspace: both obstacles, the table and the whole arm are in view, 1.4-2.4 m away.
  - name: KINECT
    kind: kinect
    pose: {position: [1.9, -0.9, 1.1], look_at: [0.35, 0.0, 0.35]}
    resolution: 320x240
    horizontal_fov_deg: 57
    rate_hz: 30
