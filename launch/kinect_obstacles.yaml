# Section 7.4 (Fig. 7.7): the cell with a pink box and a black cylinder on the table and a Kinect
# (320x240, 30 Hz) seeing them and the arm, in real time, with rt_controller holding the arm.
# sim_bridge publishes KINECT_RGB, KINECT_DEPTH and KINECT_POINTS; the obstacles are not
# published on OBSTACLES, perception must find them (docs/scenes.md).
#
#   tools/workcell launch launch/kinect_obstacles.yaml
#
# Started as in cell_realtime.yaml: the emulator first, the controller at the first DSA_STATUS.
# Format: docs/launch.md.
description: sim_bridge (kinect_obstacles scene, realtime) and rt_controller
processes:
  - name: sim_bridge
    command: ${WORKCELL_BUILD_DIR}/sim_bridge/sim_bridge
    args: [--scene, "${WORKCELL_ROOT}/sim_bridge/scenes/kinect_obstacles.yaml", --mode, realtime,
           --lcm-url, "${LCM_URL}"]
    ready: {channel: DSA_STATUS}
    ready_timeout: 20
    exit_ends_launch: true
  - name: rt_controller
    command: ${WORKCELL_BUILD_DIR}/rt_controller/rt_controller
    args: [--lcm-url, "${LCM_URL}"]
