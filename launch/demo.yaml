# The main demo's cell: tools/workcell demo runs this file (python/workcell/demo/), but it also
# runs alone:
#
#   tools/workcell launch launch/demo.yaml --set run_dir=/tmp/demo [--set linger=60]
#
# workcell_logger records every channel into run_dir; rt_controller waits for DSA_STATUS; sim_bridge
# runs the empty cell in lockstep (deterministic) paced at real time; the scripted scenario (workcell.demo.scenario)
# drives the cell and writes its figures to run_dir/results.json. When the scenario ends, the
# launch stops the others and exits with the scenario's code. Format: docs/launch.md.
description: the demo - logger, rt_controller, sim_bridge (lockstep), scripted scenario
variables:
  run_dir: ${WORKCELL_ROOT}/logs/demo   # where the log, results and payload file go
  linger: "0"                           # seconds to hold the cell at the end (for lcm-spy)
processes:
  - name: logger
    command: ${PYTHON}
    args: [-m, workcell.cli.log, demo, --dir, "${run_dir}", --lcm-url, "${LCM_URL}"]
    ready: {output: "logging"}
    stop_timeout: 10       # it closes the file on SIGINT
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for DSA_STATUS"}
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    # Lockstep (deterministic) but paced at real time: the logger keeps every tick on two cores,
    # and lcm-spy shows the cell at its real speed.
    args: [--scene, "${WORKCELL_ROOT}/sim_bridge/scenes/empty_cell.yaml", --mode, lockstep, --max-speed, "1",
           --lcm-url, "${LCM_URL}"]
    ready: {channel: DSA_STATUS}
    ready_timeout: 20
  - name: demo_scenario
    command: ${PYTHON}
    args: [-m, workcell.demo.scenario, --results, "${run_dir}/results.json", --linger, "${linger}",
           --lcm-url, "${LCM_URL}"]
    environment: {WORKCELL_DEMO_DIR: "${run_dir}"}
    exit_ends_launch: true
