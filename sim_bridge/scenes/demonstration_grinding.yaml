# demonstration_grinding: the human side of the grinding task (thesis section 5.4, Fig. 5.7c).
#
# No robot: a scripted demonstrator moves the human demonstration device (HDD) - handle bar, ATI
# Mini45 F/T sensor, an aluminium pad as the grinding tool, PhaseSpace LED markers - over the
# same plate as grinding_plate.yaml, pressing hard at its two press regions and lightly elsewhere
# (workcell.demonstration.scripts). The emulator reports the device's wrench (the Mini45 noise of
# ft_sensor) and its markers at 960 Hz (motion capture). Without a robot the scene runs free: no
# servo clock to wait for.
# The HDD carries its tool as the robot does in grinding_plate.yaml, so demonstrations recorded
# here are in the same tool frame as the robot's reproduction there.
#
# THE TWO PRESS REGIONS (the same as grinding_plate.yaml, on the plate's diagonal):
#   region A: world (0.425, -0.050), radius 0.03;  region B: world (0.575, 0.050), radius 0.03.
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: the world is where the
# robot's base_link would be (table top at z = 0), so the plate sits where it does in grinding_plate.
name: demonstration_grinding
description: Scripted human demonstrator with the HDD grinding the plate of grinding_plate.yaml (RLTT, thesis 5.4); no robot, free-running.

robot: none

# The HDD. Device frame: the Mini45's sensing frame, z pointing from the handle towards the tool.
# The pad sits where it sits on the robot: the tcp is 0.150 m beyond the sensing frame (the URDF's
# ft_sensor -> tcp) and grinding_plate.yaml puts the pad's centre 0.030 m beyond the tcp, so here
# the pad (Ø60 x 10 mm) is centred at z = 0.180 and its face is at z = 0.185.
# CHOSEN: the device's mass and centre of mass (as demonstration.yaml; the pad weighs about what
# the gripper and peg do), the marker layout (as demonstration.yaml).
hdd:
  mass: 0.8
  com: [0.0, 0.0, 0.04]
  tool_shape: {cylinder: {radius: 0.030, half_length: 0.005}}
  tool_pose: {position: [0.0, 0.0, 0.180]}
  markers:
    - [0.0, 0.0, -0.13]
    - [0.03, 0.0, -0.08]
    - [0.035, 0.0, 0.02]
    - [0.0, 0.035, 0.02]
    - [-0.035, 0.0, 0.02]
    - [0.0, -0.035, 0.02]
  mocap_rate_hz: 960
  mocap_noise: 0.0002
  # Upright over the plate's centre (device z pointing down), the pad's face 20 mm above the plate,
  # as the robot's pad starts in grinding_plate.yaml.
  initial_pose: {position: [0.50, 0.0, 0.215], rpy: [3.14159265, 0.0, 0.0]}

objects:
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  # The workpiece of grinding_plate.yaml: a 300 x 200 x 10 mm aluminium plate clamped to the
  # table (static), its top face at z = 0.010. Aluminium on aluminium: friction 0.5.
  - name: plate
    shape: {box: {size: [0.30, 0.20, 0.010]}}
    pose: {position: [0.50, 0.0, 0.005]}
    friction: 0.5
    color: [0.78, 0.79, 0.81]
