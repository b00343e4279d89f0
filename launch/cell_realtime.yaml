# The emulated cell on the wall clock: sim_bridge at 1 kHz in real time, and rt_controller
# answering each DSA_STATUS with a DSA_COMMAND.
#
#   tools/workcell launch launch/cell_realtime.yaml
#   tools/workcell launch launch/cell_realtime.yaml --set scene=cylinders_scenario_1
#
# In realtime mode sim_bridge ticks and publishes DSA_STATUS whether or not a controller answers
# (its watchdog only trips once the servo is on), so it starts first and rt_controller starts
# once the first DSA_STATUS is on the bus. The emulator is the cell's clock: when it ends (it
# runs until Ctrl-C, or --duration), the launch ends. Format: docs/launch.md.
description: sim_bridge (realtime) and rt_controller
variables:
  scene: empty_cell          # a scene of sim_bridge/scenes/ (docs/scenes.md)
processes:
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml", --mode, realtime,
           --lcm-url, "${LCM_URL}"]
    ready: {channel: DSA_STATUS}
    ready_timeout: 20        # loading the scene and Bullet takes about a second on these hosts
    exit_ends_launch: true
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--lcm-url, "${LCM_URL}"]
