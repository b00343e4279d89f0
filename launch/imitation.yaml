# Robot imitation from human motion (thesis section 3.2): rt_controller, then sim_bridge in
# lockstep with the imitation scene (a person demonstrating with the left arm, seen by the Kinect).
#
#   tools/workcell imitate [--scheme kinematic|dynamic]     (starts this file itself)
#   tools/workcell launch launch/imitation.yaml             (the cell alone, for a node of your own)
#
# As launch/cell_lockstep.yaml, with the imitation scene and real-time pace by default: the
# imitation node is Python and must see every 30 Hz skeleton and answer it before the controller's
# stream_timeout (0.1 s), which an unpaced lockstep cell running many times real time would not
# leave it. `imitate --scheme kinematic` passes controller_config: a copy of controller.yaml with a
# faster stream profile for following a person (imitation_node.STREAM_PROFILE). Format: docs/launch.md.
description: rt_controller, then sim_bridge with the imitation scene (lockstep, real-time pace)
variables:
  scene: imitation
  scene_file: ${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml
  controller_config: ${WORKCELL_ROOT}/rt_controller/config/controller.yaml
  mode: lockstep
  seed: "1"
  lockstep_timeout_ms: "100"
  max_speed: "1"
  faults: ""
processes:
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--config, "${controller_config}", --lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for DSA_STATUS"}
    required: false
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${scene_file}", --mode, "${mode}", --seed, "${seed}",
           --lockstep-timeout-ms, "${lockstep_timeout_ms}", --max-speed, "${max_speed}",
           --faults, "${faults}", --lcm-url, "${LCM_URL}"]
    ready: {channel: DSA_STATUS}
    ready_timeout: 20
    exit_ends_launch: true
