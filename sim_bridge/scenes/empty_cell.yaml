# empty_cell: the LR Mate 200iD/7L bolted to its table, nothing else in the cell.
#
# The baseline scene: servo loop, F/T sensor, gripper and lead-through teaching without
# contacts, obstacles or cameras. Format: docs/scenes.md. Units: SI (metres, radians, kg, N).
#
# Frames: the world is the robot's base_link (origin on the table top under joint 1, z up,
# x to the front of the robot). The table top is therefore the plane z = 0.
name: empty_cell
description: The robot on its table and nothing else; no cameras.

robot:
  # urdf, drivetrain and collision are left out: the project's model/ files.
  # Home: upper arm vertical, forearm horizontal, tool pointing down; TCP at (0.47, 0, 0.559).
  initial_joints: [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]

objects:
  # 1.2 m x 1.5 m x 50 mm table top; the robot stands 0.2 m from its back edge.
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
