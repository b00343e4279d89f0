# The two-arm handover (workcell.trials.handover; tools/workcell handover): the cell of
# launch/cell_dual.yaml — one rt_controller per arm, LEFT_ and RIGHT_, each avoiding the other arm
# in its collision filter, then sim_bridge with the dual_arm scene — and the planner serving both
# arms (a request names its arm and is planned against the other's latest plan or position).
#
#   tools/workcell launch launch/dual_handover.yaml [--set mode=realtime]
#
# The handover program itself is the client (it sees the baton in the Kinect's images, requests
# the plans, commands both arms and grippers). Format: docs/launch.md.
description: two rt_controllers (LEFT_, RIGHT_), sim_bridge (dual_arm), the planner for both arms
variables:
  scene: dual_arm
  scene_file: ${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml
  controller_config: ${WORKCELL_ROOT}/rt_controller/config/controller.yaml
  mode: lockstep             # or realtime (sim_bridge --mode)
  seed: "1"
  lockstep_timeout_ms: "500"
  max_speed: "0"
processes:
  - name: left_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--config, "${controller_config}", --prefix, LEFT_, --other-arm, RIGHT_, --lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for LEFT_DSA_STATUS"}
  - name: right_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--config, "${controller_config}", --prefix, RIGHT_, --other-arm, LEFT_, --lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for RIGHT_DSA_STATUS"}
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${scene_file}", --mode, "${mode}", --seed, "${seed}",
           --lockstep-timeout-ms, "${lockstep_timeout_ms}", --max-speed, "${max_speed}", --lcm-url, "${LCM_URL}"]
    ready: {channel: LEFT_DSA_STATUS}
    ready_timeout: 20
    exit_ends_launch: true
  - name: planner
    command: ${PYTHON}
    args: [-m, workcell.planning.node, --robots, "left,right", --allow-no-obstacles, --lcm-url, "${LCM_URL}"]
    ready: {output: "planner: listening"}
    ready_timeout: 60          # its imports (scipy, the core) take a while on a loaded host
