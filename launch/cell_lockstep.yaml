# The emulated cell in lockstep: sim_bridge waits for rt_controller's DSA_COMMAND before each
# tick, so simulated time runs as fast as the controller answers and runs are deterministic.
#
#   tools/workcell launch launch/cell_lockstep.yaml
#
# rt_controller starts first and waits for DSA_STATUS; sim_bridge starts once the controller
# has said it is listening, so the first tick already gets its answer. The emulator is the
# cell's clock: when it ends (Ctrl-C, or --duration), the launch ends. Format: docs/launch.md.
description: rt_controller, then sim_bridge (lockstep)
variables:
  scene: empty_cell          # a scene of sim_bridge/scenes/ (docs/scenes.md)
processes:
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--lcm-url, "${LCM_URL}"]
    # rt_controller publishes nothing before the first DSA_STATUS; this line comes once it has
    # subscribed.
    ready: {output: "waiting for DSA_STATUS"}
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml", --mode, lockstep,
           --lcm-url, "${LCM_URL}"]
    exit_ends_launch: true
