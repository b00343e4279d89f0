# demonstration: the human side of remote lead-through teaching (thesis chapter 5, Fig. 5.3).
#
# No robot: a scripted demonstrator moves the human demonstration device (HDD) - handle bar,
# ATI Mini45 F/T sensor, gripper holding the peg, PhaseSpace LED markers - and inserts the peg
# into the same hole block as peg_hole.yaml (approach, rotation, insertion, Fig. 5.8). The
# emulator reports the device's wrench (the Mini45 noise of ft_sensor) and its markers at
# 960 Hz (motion capture). Without a robot the scene runs free: no servo clock to wait for.
# The HDD carries its tool as the robot does (below), so demonstrations recorded here replay in
# peg_hole.yaml in the same tool frame.
# Hole clearance: the thesis's H7/h7 fit, 0.030 mm diametral, as in peg_hole.yaml.
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: the world is where the
# robot's base_link would be (table top at z = 0), so the block sits where it does in peg_hole.
name: demonstration
description: Scripted human demonstrator with the HDD inserting the peg into the peg-hole block (RLTT, thesis ch. 5); no robot, free-running.

robot: none

# The HDD. Device frame: the Mini45's sensing frame, z pointing from the handle towards the tool
# (as the robot's ft_sensor frame points out of the flange). The tool sits where it sits on the
# robot: the fingertips 0.150 m beyond the sensing frame (the URDF's ft_sensor -> tcp), the peg
# (the one of peg_hole.yaml, Ø25.370 x 80 mm) gripped 15 mm from its top, so it spans
# z = 0.135 .. 0.215 (tip at 0.215). The same wrench then means the same contact in both scenes.
# CHOSEN: the handle bar reaches up to z = -0.13; mass and com of the whole device.
hdd:
  mass: 0.8
  com: [0.0, 0.0, 0.04]
  tool_shape: {cylinder: {radius: 0.012685, half_length: 0.040}}
  tool_pose: {position: [0.0, 0.0, 0.175]}
  # LEDs on the top of the handle and around the body, never all hidden from the cameras.
  markers:
    - [0.0, 0.0, -0.13]
    - [0.03, 0.0, -0.08]
    - [0.035, 0.0, 0.02]
    - [0.0, 0.035, 0.02]
    - [-0.035, 0.0, 0.02]
    - [0.0, -0.035, 0.02]
  mocap_rate_hz: 960
  mocap_noise: 0.0002
  # Upright over the hole (device z pointing down), the peg's tip 50 mm above the entrance.
  initial_pose: {position: [0.45, 0.0, 0.305], rpy: [3.14159265, 0.0, 0.0]}

physics:
  solver_iterations: 60  # as in peg_hole.yaml

# The hole as the task defines it (as in peg_hole.yaml; on SIM_TRUTH for evaluation).
peg_hole: {pose: {position: [0.45, 0.0, 0.040]}, diameter: 0.025400, depth: 0.035}

objects:
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  # The hole block of peg_hole.yaml.
  - name: hole_block
    shape: {hole: {diameter: 0.025400, depth: 0.035, outer_diameter: 0.066, height: 0.040, chamfer: 0.001}}
    pose: {position: [0.45, 0.0, 0.040]}
    friction: 0.5
    color: [0.78, 0.79, 0.81]
