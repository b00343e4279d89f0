# dual_arm: the thesis's dual-arm cell (section 2.2, Figs. 2.1-2.2): two LR Mate 200iD/7L side by
# side on one table, each with its own Mini45 F/T sensor, LEHF20K2 gripper, amplifier and watchdog.
#
# The arms share the workspace between them: their bases stand 0.9 m apart (y = +0.45 left,
# y = -0.45 right, as the operator in front of the table sees them), both facing +x, so their
# reaches (0.911 m) overlap by about 0.9 m along y in front of the table's centre. A pink baton
# stands on the left arm's side for the handover demo (tall enough for one gripper at its top and
# the other 60 mm above its foot with their tools' envelopes apart); a Kinect in front sees both
# arms and the baton. The arms' links
# collide with each other and with the objects. Robot names are channel prefixes: the left arm's
# amplifier is LEFT_DSA_STATUS / LEFT_DSA_COMMAND, its frames left_base_link, left_tcp.
# CHOSEN: the 0.9 m spacing, the baton and the camera pose (the thesis gives no dimensions).
#
# Frames: world on the table top at the midpoint between the bases, z up, x to the front. Format:
# docs/scenes.md. Units: SI (metres, radians, kg, N).
name: dual_arm
description: Two LR Mates side by side on one table, each with its F/T sensor and gripper, a baton to hand over, a Kinect seeing both.

robots:
  - name: left
    robot:
      base_pose: {position: [0.0, 0.45, 0.0]}
      # Home: upper arm vertical, forearm horizontal, tool pointing down; TCP 0.47 m in front.
      initial_joints: [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]
  - name: right
    robot:
      base_pose: {position: [0.0, -0.45, 0.0]}
      initial_joints: [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]

objects:
  - name: floor
    shape: {plane: {}}
    pose: {position: [0.0, 0.0, -0.75]}
    color: [0.35, 0.35, 0.38]
  # 1.2 m x 2.0 m x 50 mm: both robots stand 0.2 m from its back edge.
  - name: table
    shape: {box: {size: [1.2, 2.0, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  # A wooden baton 36 x 36 x 220 mm standing in the left arm's half, painted the pink the Kinect
  # detector segments (workcell.perception).
  - name: baton
    shape: {box: {size: [0.036, 0.036, 0.22]}}
    pose: {position: [0.45, 0.55, 0.11]}
    movable: true
    mass: 0.17
    friction: 0.8
    color: [1.0, 0.41, 0.71]

cameras:
  - name: KINECT
    kind: kinect
    pose: {position: [1.4, 0.0, 0.9], look_at: [0.4, 0.15, 0.1]}
    resolution: 320x240
    # 10 Hz: the handover looks once; every frame costs the emulator's tick its rendering.
    rate_hz: 10
