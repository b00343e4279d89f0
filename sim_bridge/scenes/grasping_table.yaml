# grasping_table: grasp transfer by non-rigid registration (thesis chapter 6), in simulation.
#
# Several loose objects of different shapes on the table, for the perception -> grasp planning ->
# gripper loop: perception segments them in the point clouds, the grasp planner maps taught
# grasps onto them (coherent point drift) and rates them, and the robot picks them with the
# LEHF20K2 gripper (stroke 48 mm: every object has a side narrower than that). A grasp counts when
# the object can be lifted 10 cm without slipping (section 6.5).
# Two cameras: the Kinect (30 Hz, 320 x 240, centimetre noise) and a stereo camera standing in for
# the Ensenso N35 (10 Hz, higher resolution, sub-millimetre noise, section 2.3), above the table.
# Objects, sizes, masses and colours are CHOSEN; every one rests on the table top (z = 0) at the
# start and none touches another. The cup is a triangle mesh: sim_bridge/meshes/cup.obj.
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: world = base_link, table
# top at z = 0, floor at z = -0.75.
name: grasping_table
description: Loose boxes, cylinders, a capsule and a mesh cup on the table, seen by a Kinect and a stereo camera, for grasp planning (thesis ch. 6).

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
  # Wooden block 30 x 50 x 60 mm, standing, turned 20 degrees.
  - name: red_block
    shape: {box: {size: [0.03, 0.05, 0.06]}}
    pose: {position: [0.50, -0.15, 0.03], rpy_deg: [0, 0, 20]}
    movable: true
    mass: 0.063
    friction: 0.6
    color: [0.80, 0.15, 0.12]
  # Can Ø40 x 100 mm, upright.
  - name: blue_can
    shape: {cylinder: {radius: 0.02, length: 0.10}}
    pose: {position: [0.45, 0.12, 0.05]}
    movable: true
    mass: 0.12
    friction: 0.4
    color: [0.15, 0.30, 0.80]
  # Rod Ø30 x 120 mm lying along y (its z axis turned onto y).
  - name: green_rod
    shape: {cylinder: {radius: 0.015, length: 0.12}}
    pose: {position: [0.62, 0.05, 0.015], rpy_deg: [90, 0, 0]}
    movable: true
    mass: 0.06
    friction: 0.5
    color: [0.15, 0.65, 0.25]
  # Bar 120 x 30 x 40 mm lying flat, turned -30 degrees: graspable across its 30 mm side only.
  - name: yellow_bar
    shape: {box: {size: [0.12, 0.03, 0.04]}}
    pose: {position: [0.38, -0.03, 0.02], rpy_deg: [0, 0, -30]}
    movable: true
    mass: 0.10
    friction: 0.5
    color: [0.95, 0.80, 0.10]
  # Capsule Ø24 mm, 84 mm long over its caps, lying along x (its z axis turned onto x).
  - name: white_capsule
    shape: {capsule: {radius: 0.012, half_length: 0.030}}
    pose: {position: [0.66, -0.12, 0.012], rpy_deg: [0, 90, 0]}
    movable: true
    mass: 0.04
    friction: 0.5
    color: [0.92, 0.92, 0.90]
  # Ceramic cup Ø40 x 50 mm (the mesh's origin is the centre of its bottom face).
  - name: cup
    shape: {mesh: ../meshes/cup.obj}
    pose: {position: [0.56, -0.05, 0.0]}
    movable: true
    mass: 0.045
    friction: 0.6
    color: [0.90, 0.88, 0.80]

cameras:
  # Kinect on a tripod at the front right, aimed at the objects.
  - name: KINECT
    kind: kinect
    pose: {position: [1.5, -0.7, 0.9], look_at: [0.5, 0.0, 0.05]}
    resolution: 320x240
    rate_hz: 30
  # Stereo camera (Ensenso N35 stand-in) on a boom 1 m above the table, looking down at the
  # objects. CHOSEN: 640 x 512 (half the N35's 1280 x 1024: a full frame is 0.6 MB per message and
  # costs the emulator ~50 ms to render, encode and back-project), 58 degrees, 0.3-2.0 m,
  # sigma(z) = 0.2 mm + 0.4 mm/m^2 z^2.
  - name: STEREO
    kind: stereo
    pose: {position: [0.75, 0.0, 1.0], look_at: [0.52, 0.0, 0.0]}
    resolution: 640x512
    horizontal_fov_deg: 58
    rate_hz: 10
    min_range: 0.3
    max_range: 2.0
    noise_a: 0.0002
    noise_b: 0.0004
    edge_dropout: 0.2
