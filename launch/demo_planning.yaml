# The demo's planning step (thesis 7.4, Fig. 7.10, the closed loop): tools/workcell demo runs this
# file after launch/demo.yaml (python/workcell/demo/), but it also runs alone:
#
#   tools/workcell launch launch/demo_planning.yaml --set run_dir=/tmp/demo
#
# rt_controller waits for DSA_STATUS; sim_bridge runs the kinect_obstacles scene in lockstep
# (deterministic) paced at real time, so the Python perception keeps up with the Kinect's 30 Hz;
# perception finds the pink box and the black cylinder in the Kinect's images (OBSTACLES); the
# planner answers plan requests against them; the executor (workcell.cli.execute) plans the
# five segments of fig7_8 through the planner, has rt_controller execute each and measures the
# motion against the scene's true geometry, writing its rows to run_dir/planning_results.json and
# its whole report to run_dir/planning_report.json. When it ends, the launch stops the others and
# exits with its code. Format: docs/launch.md.
description: the demo's closed loop - rt_controller, sim_bridge (kinect_obstacles, lockstep), perception, planner, executor
variables:
  run_dir: ${WORKCELL_ROOT}/logs/demo   # where the results go
  scenario: ${WORKCELL_ROOT}/python/workcell/planning/scenarios/fig7_8.yaml
  scene_file: ${WORKCELL_ROOT}/sim_bridge/scenes/kinect_obstacles.yaml
processes:
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--lcm-url, "${LCM_URL}"]
    ready: {output: "waiting for DSA_STATUS"}
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${scene_file}", --mode, lockstep, --max-speed, "1", --lcm-url, "${LCM_URL}"]
    ready: {channel: DSA_STATUS}
    ready_timeout: 20
  - name: perception
    command: ${PYTHON}
    args: [-m, workcell.perception.node, --lcm-url, "${LCM_URL}"]
    ready: {channel: OBSTACLES}
    ready_timeout: 20
  - name: planner
    command: ${PYTHON}
    args: [-m, workcell.planning.node, --lcm-url, "${LCM_URL}"]
    ready: {output: "planner: listening"}
    ready_timeout: 20
  - name: executor
    command: ${PYTHON}
    args: [-m, workcell.cli.execute, --scenario, "${scenario}", --scene, "${scene_file}",
           --expect-obstacles, "pink_obstacle,black_obstacle", --blocked, "3,4",
           --results, "${run_dir}/planning_results.json", --report, "${run_dir}/planning_report.json",
           --lcm-url, "${LCM_URL}"]
    exit_ends_launch: true
