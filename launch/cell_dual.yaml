# The two-arm cell (thesis section 2.2) in lockstep: one rt_controller per arm, each on its own
# prefixed channels and clocked by its own amplifier's DSA_STATUS, each seeing the other arm's
# capsules (from the other's CONTROLLER_STATUS) as moving obstacles of its collision filter; then
# sim_bridge with both robots in one Bullet world. In lockstep each tick waits for both arms'
# DSA_COMMANDs.
#
#   tools/workcell launch launch/cell_dual.yaml [--set mode=realtime]
#
# Channels: LEFT_DSA_STATUS, LEFT_CONTROLLER_COMMAND, ... and RIGHT_... (docs/channels.md, "Two
# arms"); the cell's own channels (cameras, OBSTACLES, FRAMES, SIM_CLOCK, SIM_TRUTH) keep their
# names. A controller that dies trips its own amplifier's watchdog; the other arm goes on.
# Format: docs/launch.md.
description: two rt_controllers (LEFT_, RIGHT_), then sim_bridge with the dual_arm scene (lockstep)
variables:
  scene: dual_arm            # a scene of sim_bridge/scenes/ with robots named left and right ...
  scene_file: ${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml   # ... or any such scene file
  controller_config: ${WORKCELL_ROOT}/rt_controller/config/controller.yaml
  mode: lockstep             # or realtime (sim_bridge --mode)
  seed: "1"
  lockstep_timeout_ms: "100"
  max_speed: "0"
  faults: ""
  left_other_arm: RIGHT_     # whose capsules each controller's collision filter avoids; "" = none
  right_other_arm: LEFT_
processes:
  - name: left_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--config, "${controller_config}", --prefix, LEFT_, --other-arm, "${left_other_arm}", --lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for LEFT_DSA_STATUS"}
    required: false
  - name: right_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--config, "${controller_config}", --prefix, RIGHT_, --other-arm, "${right_other_arm}", --lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for RIGHT_DSA_STATUS"}
    required: false
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${scene_file}", --mode, "${mode}", --seed, "${seed}",
           --lockstep-timeout-ms, "${lockstep_timeout_ms}", --max-speed, "${max_speed}",
           --faults, "${faults}", --lcm-url, "${LCM_URL}"]
    ready: {channel: LEFT_DSA_STATUS}
    ready_timeout: 20
    exit_ends_launch: true
