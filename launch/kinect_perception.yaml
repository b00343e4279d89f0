# Section 7.4 (Fig. 7.7) with perception: the kinect_obstacles cell in real time, rt_controller
# holding the arm, and the obstacle detection process (workcell.perception.node), which finds the
# pink box and the black cylinder in KINECT_RGB + KINECT_DEPTH and publishes them on OBSTACLES at
# the camera rate (docs/perception.md). The scene marks neither as a known obstacle, so every
# OBSTACLES message comes from perception.
#
#   tools/workcell launch launch/kinect_perception.yaml
#   tools/workcell launch launch/kinect_perception.yaml --set inflation=0.05
#
# Started as in cell_realtime.yaml: the emulator first, the controller at the first DSA_STATUS,
# then perception, which takes the camera's pose from sim_bridge's FRAMES. Ctrl-C stops them all;
# perception prints its latency (image -> obstacle message, p50 / p99) as it stops.
# Format: docs/launch.md.
description: sim_bridge (kinect_obstacles, realtime), rt_controller and obstacle detection
variables:
  scene: kinect_obstacles    # a scene of sim_bridge/scenes/ with a KINECT camera
  inflation: "0.02"          # m, safety margin added to every side of a detected obstacle
processes:
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${WORKCELL_ROOT}/sim_bridge/scenes/${scene}.yaml", --mode, realtime,
           --lcm-url, "${LCM_URL}"]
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
