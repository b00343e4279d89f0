# One executed grasp's cell (thesis 6.5, Fig. 6.4) in lockstep: rt_controller, sim_bridge on a
# scene with the object on the table, and perception_pcl removing the empty workspace's background
# snapshot (taken before by launch/grasping_perception.yaml's snapshot and empty_cell) and
# publishing the object on OBJECT_CLOUDS. workcell.trials.grasping starts it per trial through
# workcell.cell.LockstepCell; alone:
#
#   tools/workcell launch launch/cell_grasping.yaml --set scene_file=TRIAL/scene.yaml --set background=FILE
#
# Format: docs/launch.md; the segmentation options: docs/perception_pcl.md.
description: rt_controller, sim_bridge (lockstep) and perception_pcl on one grasp trial's scene
variables:
  scene_file: ${WORKCELL_ROOT}/sim_bridge/scenes/grasping_table.yaml
  controller_config: ${WORKCELL_ROOT}/rt_controller/config/controller.yaml
  camera: STEREO
  background: ${WORKCELL_BUILD_DIR}/perception_pcl/grasping_table_empty_STEREO.lcm
  seed: "1"
  lockstep_timeout_ms: "500"
  # One object on the table: a 25 mm DBSCAN radius keeps a toy arm's sparsely seen upright links
  # in one cluster; then the table's few leftover noisy points would join it, so everything below
  # 3 mm above the table goes (the default 5 mm background distance alone would cut the lower
  # half off a flat wrench).
  background_distance: "0.003"
  region: "-2,-2,0.003,2,2,2.5"
  eps: "0.025"
processes:
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--config, "${controller_config}", --lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for DSA_STATUS"}
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${scene_file}", --mode, lockstep, --seed, "${seed}",
           --lockstep-timeout-ms, "${lockstep_timeout_ms}", --lcm-url, "${LCM_URL}"]
    ready: {channel: DSA_STATUS}
    ready_timeout: 20
    exit_ends_launch: true
  - name: perception_pcl
    command: ${WORKCELL_BUILD_DIR}/perception_pcl/perception_pcl
    args: [--camera, "${camera}", --background, "${background}",
           --background-distance, "${background_distance}", --region, "${region}", --eps, "${eps}",
           --lcm-url, "${LCM_URL}"]
    ready: {output: "OBJECT_CLOUDS on"}
