# Section 6.5 (Fig. 6.4) in the emulator: the grasping_table cell in real time with the point-cloud
# perception process perception_pcl (docs/perception_pcl.md), which publishes the objects on the
# table on OBJECT_CLOUDS (one segmented_object_t each: points, normals, centroid, extent) for the
# grasp planner.
#
#   tools/workcell launch launch/grasping_perception.yaml
#   tools/workcell launch launch/grasping_perception.yaml --only snapshot,empty_cell   # the snapshot alone
#   tools/workcell launch launch/grasping_perception.yaml --set camera=KINECT \
#       --set background_distance=0.012 --set eps=0.025 --set min_samples=3 --set min_cluster_points=5
#
# First the empty workspace: sim_bridge runs grasping_table_empty.yaml (the same robot, table and
# cameras without the loose objects) for two simulated seconds while perception_pcl takes the
# snapshot of its first clouds and writes it to ${background}. Then the cell: sim_bridge on
# grasping_table.yaml in real time, rt_controller holding the arm where the snapshot saw it, and
# perception_pcl removing that background. Ctrl-C stops them all; perception_pcl prints its
# processing time per cloud (p50 / p99) as it stops. Format: docs/launch.md.
description: grasping_table (realtime), rt_controller and perception_pcl on the stereo camera's clouds
variables:
  scene: grasping_table              # a scene of sim_bridge/scenes/ with the camera ...
  scene_file: ${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml          # ... or any scene file
  empty_scene: grasping_table_empty  # the same cell without the objects: the background ...
  empty_scene_file: ${WORKCELL_ROOT}/sim_bridge/scenes/${empty_scene}.yaml  # ... or any scene file
  snapshot_frames: "10"              # clouds of the empty workspace in the snapshot
  empty_duration: "2"                # simulated s of the empty workspace (enough for the frames)
  camera: STEREO                     # STEREO (the Ensenso stand-in of section 6.5) or KINECT
  background: ${WORKCELL_BUILD_DIR}/perception_pcl/${empty_scene}_${camera}.lcm
  # Segmentation (perception_pcl --help); the defaults suit the stereo camera's sub-mm noise, the
  # Kinect's centimetre noise and ~10 points per object need the looser values above.
  background_distance: "0.005"   # m
  eps: "0.0125"                  # m, DBSCAN radius
  min_samples: "4"               # DBSCAN core-point neighbours
  min_cluster_points: "10"       # voxels
processes:
  - name: snapshot
    command: ${WORKCELL_BUILD_DIR}/perception_pcl/perception_pcl
    args: [--camera, "${camera}",
           --snapshot-frames, "${snapshot_frames}", --save-background, "${background}",
           --background-distance, "${background_distance}", --lcm-url, "${LCM_URL}"]
    required: false
    ready: {output: "waiting for FRAMES"}    # the camera's pose comes from empty_cell, started next
  - name: empty_cell
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${empty_scene_file}", --mode, freerun,
           --max-speed, 1, --duration, "${empty_duration}", --lcm-url, "${LCM_URL}"]
    required: false
    ready: {output: "stopped after"}
    ready_timeout: 30
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${scene_file}", --mode, realtime,
           --lcm-url, "${LCM_URL}"]
    ready: {channel: DSA_STATUS}
    ready_timeout: 20
    exit_ends_launch: true
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--lcm-url, "${LCM_URL}"]
  - name: perception_pcl
    command: ${WORKCELL_BUILD_DIR}/perception_pcl/perception_pcl
    args: [--camera, "${camera}",
           --background, "${background}", --background-distance, "${background_distance}",
           --eps, "${eps}", --min-samples, "${min_samples}", --min-cluster-points, "${min_cluster_points}",
           --lcm-url, "${LCM_URL}"]
    ready: {channel: OBJECT_CLOUDS}
    ready_timeout: 20
