# The emulated cell in lockstep: sim_bridge waits for rt_controller's DSA_COMMAND before each
# tick, so simulated time runs as fast as the controller answers and runs are deterministic.
#
#   tools/workcell launch launch/cell_lockstep.yaml [--set scene=peg_hole]
#
# rt_controller starts first and waits for DSA_STATUS; sim_bridge starts once the controller
# has said it is listening, so the first tick already gets its answer. The emulator is the
# cell's clock: when it ends (Ctrl-C, or --duration), the launch ends. rt_controller is not
# required: when it dies the emulated amplifier's watchdog trips, as a real one would, and the
# cell stays up for a new controller. The trials and tests start this file through
# workcell.cell.LockstepCell with the variables below. Format: docs/launch.md.
description: rt_controller, then sim_bridge (lockstep)
variables:
  scene: empty_cell          # a scene of sim_bridge/scenes/ (docs/scenes.md) ...
  scene_file: ${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml   # ... or any scene file
  controller_config: ${WORKCELL_ROOT}/rt_controller/config/controller.yaml
  mode: lockstep             # or realtime (sim_bridge --mode)
  seed: "1"                  # every noise source of the emulator
  lockstep_timeout_ms: "100" # a tick without the controller's answer waits at most this long
  max_speed: "0"             # at most this many times real time (0: no limit)
  faults: ""                 # a fault file for sim_bridge --faults (docs/faults.md); "" = none
processes:
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--config, "${controller_config}", --lcm-url, "${LCM_URL}"]
    # rt_controller publishes nothing before the first DSA_STATUS; this line comes once it has
    # subscribed.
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
