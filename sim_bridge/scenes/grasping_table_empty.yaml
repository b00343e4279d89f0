# grasping_table_empty: grasping_table.yaml without its loose objects - the empty workspace.
#
# The same robot (at the same initial joints), table and cameras as grasping_table.yaml, so that a
# snapshot of this scene's point clouds is the background that perception_pcl removes from
# grasping_table's (docs/perception_pcl.md):
#
#   sim_bridge --scene sim_bridge/scenes/grasping_table_empty.yaml --mode freerun --max-speed 1 &
#   perception_pcl --scene sim_bridge/scenes/grasping_table_empty.yaml --save-background empty.lcm
#   # then, with sim_bridge on grasping_table.yaml: perception_pcl ... --background empty.lcm
#
# Keep the robot, floor, table and cameras equal to grasping_table.yaml's (python/tests/
# test_perception_pcl.py checks it).
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: world = base_link, table
# top at z = 0, floor at z = -0.75.
name: grasping_table_empty
description: grasping_table's robot, table and cameras without the loose objects, the empty workspace for perception's background snapshot.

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
