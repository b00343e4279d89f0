# peg_hole: the H7/h7 peg-hole insertion testbed of thesis Table 5.1 (section 5.4), robot side.
#
# The robot reproduces the insertion skill learned by remote lead-through teaching: the peg is
# held in the gripper (the payload below) above a hole block on the table, and the skill model
# turns the F/T wrench into corrective velocities. demonstration.yaml is the human side, with
# the same block. Format: docs/scenes.md. Units: SI (metres, radians, kg, N).
#
# CLEARANCE. Thesis Table 5.1: hole diameter 25.400 +0.003/-0 mm (H7), peg 25.400 +0/-0.030 mm
# (h7), both aluminium T6101: 0 to 33 micrometres of diametral play. Bullet cannot resolve that
# in a metre-scaled scene: contacts carry a collision margin (0.2 mm here) and, at the 1 kHz step,
# settle and jitter by tenths of a millimetre under insertion forces of ~10 N.
# CHOSEN: the peg keeps its real size, Ø25.385 mm (the middle of its h7 band), and the hole is
# widened to Ø25.885 mm: 0.5 mm diametral clearance, 0.25 mm per side.
# Why 0.5 mm: a throwaway Bullet check (this ring, a spring-driven peg, 1 kHz, 50 iterations,
# ERP 0.2) inserted straight without trouble at every clearance from 0.03 to 1 mm, but under a
# 5 N side load the contact jittered by 0.05-0.3 mm per step and sank into the wall. A per-side
# gap of 0.25 mm stays above that jitter, so a peg pressed against one wall does not also touch
# the opposite one; tighter gaps were no more stable and only made numerical wedging likelier.
# Alignment still matters as in the thesis: a peg inserted 30 mm can tilt by at most about
# 0.5/30 rad = 1 degree, at 5 mm engagement about 6 degrees, before it jams, so the approach,
# rotation and insertion phases of Fig. 5.8 keep their character. Do not read micrometre-scale
# friction or jamming forces from this scene; the side-load sinking is for the physics settings
# to fix, not for the clearance to hide.
#
# Frames: world = base_link, table top at z = 0.
name: peg_hole
description: H7/h7 peg-hole insertion (thesis Table 5.1) with the hole widened to 0.5 mm clearance; the peg is the robot's payload.

robot:
  # TCP pointing straight down at (0.45, 0, 0.135): the peg's tip 30 mm above the hole entrance.
  initial_joints: [0.0, 0.4012, -0.6807, 0.0, -0.4889, 0.0]

# The peg: aluminium, Ø25.385 x 80 mm, gripped 15 mm from its top, its axis on the TCP's z.
# In the TCP frame it spans z = -0.015 .. 0.065 (tip at 0.065). Mass = 2700 kg/m^3 x volume;
# com and inertia (a uniform solid cylinder) follow from the shape.
payload:
  mass: 0.1093
  shape: {cylinder: {radius: 0.0126925, half_length: 0.040}}
  shape_pose: {position: [0.0, 0.0, 0.025]}

physics:
  # Finer than the default 0.5 mm for the 0.25 mm per-side play, more iterations (60: with 100 the
  # emulator ran 4.6x real time with the peg pressed into the hole, below the 5x goal) for the
  # many simultaneous wall contacts.
  collision_margin: 0.0002
  solver_iterations: 60

# The hole as the task defines it (what trials are judged against, on SIM_TRUTH): the entrance
# centre, the axis up; the walls below realise it.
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
