# kinect_human: a person beside the robot, tracked by the Kinect (than-aware behaviouz: the Kinect publishes
# colour, depth and the 20-joint skeleton (KINECT_SKELETON) of a scripted human who stands beside
# the robot's table and waves. The thesis measured about 0.1 s of skeleton latency and notes
# noisy, occasionally wrong joint estimates; the human's latency and skeleton_noise model that.
# Placement is CHOSEN: the person stands on the floor 1.1 m to the robot's right (-y), beyond
# the table's edge, facing +x; the Kinect faces the person from 2.9 m, with the robot in view.
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: world = base_link, table
# top at z = 0, floor at z = -0.75.
name: kinect_human
description: A scripted human waving beside thõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõõe robot, seen by the Kinect (skeleton, colour, depth).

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

cameras:
  # On a tripod 0.95 m above the floor, aimed at the person's hips; the whole body (floor to
  # about 1.75 m) and the robot fit in the 57 x 44 degree view.
  - name: KINECT
    kind: kinect
    pose: {position: [3.2, -1.0, 0.2], look_at: [0.3, -0.8, 0.1]}
    resolution: 320x240
    rate_hz: 30

human:
  position: [0.3, -1.1, -0.75]   # on the floor
  heading_deg: 0                 # facing +x, towards the Kinect
  motion: wave
  period: 4.0
  skeleton_noise: 0.01
  latency: 0.1
