# demonstration: the human side of remote lead-through teaching (thesis chapter 5, Fig. 5.3).
#
# No robot: a scripted demonstrator moves the human demonstration device (HDD) - handle bar,
# ATI Mini45 F/T sensor, gripper holding the peg, PhaseSpace LED markers - and inserts the peg
# into the same hole block as peg_hole.yaml (approach, rotation, insertion, Fig. 5.8). The
# emulator reports the device's wrench (the Mini45 noise of ft_sensor) and its markers at
# 960 Hz (motion capture). Without a robot the scene runs free: no servo clock to wait for.
# The HDD carries its tool as the robot does (below), so demonstrations recorded here replay in
# peg_hole.yaml in the same tool frame.
# Hole clearance: 0.5 mm diametral, widened from the real H7/h7 fit for Bullet; the reasons are
# given in peg_hole.yaml.
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: the world is where the
# robot's base_link would be (table top at z = 0), so the block sits where it does in peg_hole.
name: demonstration
description: Scripted human demonstrator with the HDD inserting the peg into the peg-hole block (RLTT, thesis ch. 5); no robot, free-running.

robot: none

# The HDD. Device frame: the Mini45's sensing frame, z pointing from the handle towards the tool
# (as the robot's ft_sensor frame points out of the flange). The tool sits where it sits on the
# robot: the fingertips 0.150 m beyond the sensing frame (the URDF's ft_sensor -> tcp), the peg
# (the one of peg_hole.yaml, Ø25.385 x 80 mm) gripped 15 mm from its top, so it spans
# z = 0.135 .. 0.215 (tip at 0.215). The same wrench then means the same contact in both scenes.
# CHOSEN: the handle bar reaches up to z = -0.13; mass and com of the whole device.
hdd:
  mass: 0.8
  com: [0.0, 0.0, 0.04]
  tool_shape: {cylinder: {radius: 0.0126925, half_length: 0.040}}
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
  # As in peg_hole.yaml: the 0.25 mm per-side play needs a fine margin and many iterations.
  collision_margin: 0.0002
  solver_iterations: 100

# The hole as the task defines it (as in peg_hole.yaml; on SIM_TRUTH for evaluation).
peg_hole: {pose: {position: [0.45, 0.0, 0.040]}, diameter: 0.025885, depth: 0.035}

objects:
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]
  # The hole block: an aluminium (T6101) base plate and, on it, a ring of 36 boxes whose inner
  # faces are tangent to the hole's circle (every 10 degrees, box x pointing away from the axis).
  # Bullet resolves box-cylinder contacts far more robustly than a concave triangle mesh, and 36
  # faces keep the polygon within 0.05 mm of a circle (1/cos(5 deg) of the inradius). The ring
  # is 20 mm thick (outer diameter about 66 mm) and 35 mm deep; the hole axis is at
  # (0.45, 0, z), its entrance at z = 0.040 and its bottom at z = 0.005.
  # Each wall box: half extents 10 mm radial, 2.9 mm tangential (>= (r + 20 mm) tan 5 deg, so
  # neighbours close up), 17.5 mm high; centre at radius r + 10 mm = 22.9425 mm.
  - name: hole_base
    shape: {box: {size: [0.1, 0.1, 0.005]}}
    pose: {position: [0.45, 0.0, 0.0025]}
    friction: &alu_mu 0.5
    color: &alu [0.78, 0.79, 0.81]
  - {name: hole_wall_00, shape: &wall {box: {half_extents: [0.010, 0.0029, 0.0175]}}, pose: {position: [0.4729425,  0.0000000, 0.0225], rpy_deg: [0, 0, 0]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_01, shape: *wall, pose: {position: [0.4725940,  0.0039839, 0.0225], rpy_deg: [0, 0, 10]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_02, shape: *wall, pose: {position: [0.4715589,  0.0078468, 0.0225], rpy_deg: [0, 0, 20]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_03, shape: *wall, pose: {position: [0.4698688,  0.0114712, 0.0225], rpy_deg: [0, 0, 30]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_04, shape: *wall, pose: {position: [0.4675750,  0.0147472, 0.0225], rpy_deg: [0, 0, 40]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_05, shape: *wall, pose: {position: [0.4647472,  0.0175750, 0.0225], rpy_deg: [0, 0, 50]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_06, shape: *wall, pose: {position: [0.4614712,  0.0198688, 0.0225], rpy_deg: [0, 0, 60]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_07, shape: *wall, pose: {position: [0.4578468,  0.0215589, 0.0225], rpy_deg: [0, 0, 70]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_08, shape: *wall, pose: {position: [0.4539839,  0.0225940, 0.0225], rpy_deg: [0, 0, 80]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_09, shape: *wall, pose: {position: [0.4500000,  0.0229425, 0.0225], rpy_deg: [0, 0, 90]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_10, shape: *wall, pose: {position: [0.4460161,  0.0225940, 0.0225], rpy_deg: [0, 0, 100]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_11, shape: *wall, pose: {position: [0.4421532,  0.0215589, 0.0225], rpy_deg: [0, 0, 110]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_12, shape: *wall, pose: {position: [0.4385288,  0.0198688, 0.0225], rpy_deg: [0, 0, 120]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_13, shape: *wall, pose: {position: [0.4352528,  0.0175750, 0.0225], rpy_deg: [0, 0, 130]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_14, shape: *wall, pose: {position: [0.4324250,  0.0147472, 0.0225], rpy_deg: [0, 0, 140]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_15, shape: *wall, pose: {position: [0.4301312,  0.0114712, 0.0225], rpy_deg: [0, 0, 150]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_16, shape: *wall, pose: {position: [0.4284411,  0.0078468, 0.0225], rpy_deg: [0, 0, 160]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_17, shape: *wall, pose: {position: [0.4274060,  0.0039839, 0.0225], rpy_deg: [0, 0, 170]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_18, shape: *wall, pose: {position: [0.4270575,  0.0000000, 0.0225], rpy_deg: [0, 0, 180]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_19, shape: *wall, pose: {position: [0.4274060, -0.0039839, 0.0225], rpy_deg: [0, 0, 190]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_20, shape: *wall, pose: {position: [0.4284411, -0.0078468, 0.0225], rpy_deg: [0, 0, 200]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_21, shape: *wall, pose: {position: [0.4301312, -0.0114713, 0.0225], rpy_deg: [0, 0, 210]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_22, shape: *wall, pose: {position: [0.4324250, -0.0147472, 0.0225], rpy_deg: [0, 0, 220]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_23, shape: *wall, pose: {position: [0.4352528, -0.0175750, 0.0225], rpy_deg: [0, 0, 230]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_24, shape: *wall, pose: {position: [0.4385288, -0.0198688, 0.0225], rpy_deg: [0, 0, 240]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_25, shape: *wall, pose: {position: [0.4421532, -0.0215589, 0.0225], rpy_deg: [0, 0, 250]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_26, shape: *wall, pose: {position: [0.4460161, -0.0225940, 0.0225], rpy_deg: [0, 0, 260]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_27, shape: *wall, pose: {position: [0.4500000, -0.0229425, 0.0225], rpy_deg: [0, 0, 270]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_28, shape: *wall, pose: {position: [0.4539839, -0.0225940, 0.0225], rpy_deg: [0, 0, 280]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_29, shape: *wall, pose: {position: [0.4578468, -0.0215589, 0.0225], rpy_deg: [0, 0, 290]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_30, shape: *wall, pose: {position: [0.4614712, -0.0198688, 0.0225], rpy_deg: [0, 0, 300]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_31, shape: *wall, pose: {position: [0.4647472, -0.0175750, 0.0225], rpy_deg: [0, 0, 310]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_32, shape: *wall, pose: {position: [0.4675750, -0.0147472, 0.0225], rpy_deg: [0, 0, 320]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_33, shape: *wall, pose: {position: [0.4698688, -0.0114713, 0.0225], rpy_deg: [0, 0, 330]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_34, shape: *wall, pose: {position: [0.4715589, -0.0078468, 0.0225], rpy_deg: [0, 0, 340]}, friction: *alu_mu, color: *alu}
  - {name: hole_wall_35, shape: *wall, pose: {position: [0.4725940, -0.0039839, 0.0225], rpy_deg: [0, 0, 350]}, friction: *alu_mu, color: *alu}
