# Section 7.4 (Figs. 7.7, 7.10) as processes: the kinect_obstacles cell in real time, rt_controller
# holding the arm, obstacle detection (workcell.perception.node: the pink box and the black
# cylinder from KINECT_RGB + KINECT_DEPTH onto OBSTACLES) and the planner (workcell.planning.node:
# PLAN_REQUEST -> PLAN_RESULT, CFS + temporal optimisation against the latest OBSTACLES and the
# table; docs/planning.md).
#
#   tools/workcell launch launch/planning.yaml
#   tools/workcell launch launch/planning.yaml --set inflation=0.05 --set max_obstacle_age=0.5
#   tools/workcell launch launch/planning.yaml --set mode=lockstep --set max_speed=1   # deterministic
#
# Started as in kinect_perception.yaml: the emulator first, the controller at the first
# DSA_STATUS, then perception (ready at its first OBSTACLES), then the planner, which is ready
# when it says it is listening. A requester sends plan_request_t on PLAN_REQUEST; the planner
# answers on PLAN_RESULT and does not command the controller itself: the executor does
# (python -m workcell.cli.execute --scenario FILE, docs/planning.md). In lockstep the
# emulator waits for the controller's answer each tick (until then it steps every
# --lockstep-timeout-ms); max_speed 1 paces it at real time, so the Python perception keeps up
# with the Kinect's 30 Hz of simulated time. Format: docs/launch.md.
description: sim_bridge (kinect_obstacles), rt_controller, obstacle detection and the CFS planner
variables:
  scene: kinect_obstacles    # a scene of sim_bridge/scenes/ with a KINECT camera
  mode: realtime             # sim_bridge's time: realtime, or lockstep (deterministic)
  max_speed: "0"             # lockstep: at most this many times real time (0: no limit)
  inflation: "0.02"          # m, perception's safety margin on every side of a detected obstacle
  max_obstacle_age: "1.0"    # s, the planner refuses an older obstacle list
processes:
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml", --mode, "${mode}",
           --max-speed, "${max_speed}", --lcm-url, "${LCM_URL}"]
    ready: {channel: DSA_STATUS}
    ready_timeout: 20
    exit_ends_launch: true
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--lcm-url, "${LCM_URL}"]
  - name: perception
    command: ${PYTHON}
    args: [-m, workcell.perception.node, --inflation, "${inflation}", --lcm-url, "${LCM_URL}"]
    ready: {channel: OBSTACLES}
    ready_timeout: 20
  - name: planner
    command: ${PYTHON}
    args: [-m, workcell.planning.node, --max-obstacle-age, "${max_obstacle_age}", --lcm-url, "${LCM_URL}"]
    ready: {output: "planner: listening"}
    ready_timeout: 20
