# imitation: a person demonstrating with the left arm for the robot to imitate (thesis chapter 3,
# section 3.2, Figs. 3.3 and 3.5), tracked by the Kinect.
#
# The person moves the left arm in the sagittal plane (shoulder and elbow flexion, two sines each
# with no common period, peak speeds about 1.2 and 1.5 rad/s) with a little abduction, so that
# the hand also moves sideways. KINECT_SKELETON arrives 0.1 s late as the thesis measured;
# KINECT_SKELETON_TRUTH carries the true, undelayed joints beside it for the evaluation only.
# skeleton_noise CHOSEN 2 mm per joint and axis: the smoothed skeleton's jitter of a person
# standing still at 2.5 m, below the 1 cm of the kinect_human scene (which also stands for gross
# errors). Its effect on the figures: at 2 mm the (3.2)-(3.3) angles of a 0.29 m upper arm jitter
# by about 0.01 rad a frame, already the thesis's compensated RMS (`tools/workcell imitate
# --skeleton-noise` runs any other level). Placement is CHOSEN for a clear view of the left
# arm: the person stands 1.1 m to the robot's right (-y) beyond the table's edge, facing +x, and the Kinect
# faces them from 2.5 m at hip height: the arm moves in the open, towards the sensor.
# Format: docs/scenes.md. Units: SI (metres, radians, kg, N). Frames: world = base_link, table
# top at z = 0, floor at z = -0.75.
name: imitation
description: A person demonstrating with the left arm for the robot to imitate, seen by the Kinect.

robot:
  # Home: upper arm vertical, forearm horizontal, tool pointing down; TCP at (0.47, 0, 0.559).
  initial_joints: [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]

objects:
  - name: floor
    shape: {plane: {}}
    pose: {position: [0.0, 0.0, -0.75]}
    color: [0.35, 0.35, 0.38]
  - name: table
    shape: {box: {size: [1.2, 1.5, 0.05]}}
    pose: {position: [0.4, 0.0, -0.025]}
    friction: 0.5
    color: [0.55, 0.50, 0.45]

cameras:
  # On a tripod at hip height in front of the person; a small image (the skeleton is what this
  # scene is for, and a lockstep run renders every frame).
  - name: KINECT
    kind: kinect
    pose: {position: [2.8, -1.1, 0.2], look_at: [0.3, -1.1, 0.2]}
    resolution: 160x120
    rate_hz: 30
    publish_point_cloud: false

human:
  position: [0.3, -1.1, -0.75]   # on the floor
  heading_deg: 0                 # facing +x, towards the Kinect
  motion: imitate
  period: 4.0                    # s: the slowest sine's; the others at irrational ratios of it
  skeleton_noise: 0.002          # m, CHOSEN (above)
  latency: 0.1                   # s, as the thesis measured
