# One scripted RLTT demonstration, recorded (thesis ch. 5; docs/demonstration.md). The generator
# (tools/workcell demonstrate, python -m workcell.demonstration.generate) runs this file once per
# demonstration on a private LCM URL; it also runs alone:
#
#   tools/workcell launch launch/demonstration.yaml --set task=insertion --set seed=3 --set run_dir=/tmp/demo
#   tools/workcell launch launch/demonstration.yaml --set task=grinding --set scene=demonstration_grinding --set seed=3
#
# workcell_logger records the device's channels, the phase labels and the clock into run_dir; the
# scripted demonstrator waits for SIM_CLOCK; sim_bridge runs the demonstration scene free-running
# (no robot, so no lockstep) at most max_speed times real time, so that the logger and the
# demonstrator keep up. When the demonstrator has played its script it exits, and the launch stops
# sim_bridge and then the logger (reverse start order) and exits with the demonstrator's code.
# Format: docs/launch.md.
description: one scripted demonstration - logger, demonstrator, sim_bridge (free-running demonstration scene)
variables:
  task: insertion                     # insertion or grinding
  scene: demonstration                # demonstration (insertion) or demonstration_grinding
  seed: "0"                           # the script's variability and the emulator's noise
  demonstration: "0"                  # its number in the set, carried on DEMO_PHASE
  run_dir: ${WORKCELL_ROOT}/logs/demonstration
  log_name: demonstration             # the log is run_dir/<log_name>-<time>.lcmlog
  max_speed: "2"                      # times real time, at most
  duration: "120"                     # simulated seconds after which sim_bridge stops regardless
processes:
  - name: logger
    command: ${PYTHON}
    args: [-m, workcell.cli.log, "${log_name}", --dir, "${run_dir}",
           --channels, "HDD_.*|DEMO_PHASE|SIM_CLOCK", --lcm-url, "${LCM_URL}"]
    ready: {output: "logging"}
    stop_timeout: 10       # it closes the file on SIGINT
  - name: demonstrator
    command: ${PYTHON}
    args: [-m, workcell.demonstration.demonstrator, "${task}", --seed, "${seed}",
           --demonstration, "${demonstration}", --lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for SIM_CLOCK"}
    ready_timeout: 20
    exit_ends_launch: true
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml", --mode, freerun,
           --max-speed, "${max_speed}", --seed, "${seed}", --duration, "${duration}",
           --lcm-url, "${LCM_URL}"]
