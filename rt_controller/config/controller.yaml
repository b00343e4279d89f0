# rt_controller configuration (see docs/rt_controller.md). SI units; joint lists joint_1 first.
#
# Servo (Fig. 2.3): PID per joint on the motor encoders, joint side, plus the model feedforward.
# CHOSEN for about 10 Hz position bandwidth with the reflected motor inertias of
# model/lrmate200id7l_drivetrain.yaml (N^2 J_m + the link's own inertia): kp = J w^2,
# kd = 1.6 J w with w = 60 rad/s, ki = 2 kp (integral time 0.5 s), clamped integrators.
servo:
  kp: [8640, 15840, 3600, 295, 320, 115]
  ki: [17000, 32000, 7200, 600, 640, 230]
  kd: [230, 422, 96, 7.9, 8.5, 3.1]
  integral_limit: [40, 60, 20, 4, 4, 2]

# Streams (CARTESIAN_VELOCITY twists, F/T for lead-through) older than this stop the robot
# smoothly within the acceleration limits.
stream_timeout: 0.1
joint_speed_fraction: 0.5         # of the URDF speed limits for JOINT_TARGET at speed_scale 1
cartesian_speed: 0.25             # m/s
cartesian_angular_speed: 1.0      # rad/s
cartesian_acceleration: 1.0       # m/s^2
cartesian_angular_acceleration: 4.0

lead_through:                     # compliance (3.13), damping gains of thesis section 4.4
  linear_damping: 0.07            # m/(N s)
  angular_damping: 0.06           # rad/(N m s)
  force_deadband: 2.0             # N
  torque_deadband: 0.2            # N m

collision_filter:                 # chapter 4
  enabled: true
  relaxed: true                   # (4.11); false = the equality version (4.9)-(4.10)
  alpha: 6.0
  d0: 0.15                        # m

hybrid:                           # MODE_HYBRID_FORCE and MODE_CARTESIAN_PATH
  force_gain: 0.002               # m/(N s), rad/(N m s): admittance on the force-controlled tool axes
  pose_gain: 20.0                 # 1/s: pull of the reference back onto its path
  # s, low-pass on the wrench the skill model reads. The models are learned from wrenches averaged
  # over 10 ms bins; unfiltered, the correction closes a fast loop through the payload's inertia
  # (measured with a learned peg-in-hole model: the arm shakes for 0.005 and 0.01, not for 0.05).
  skill_filter: 0.05

stream:                           # MODE_STREAM: TELEOP_TARGET through the per-joint generator
  speed_fraction: 0.25            # of the URDF joint speed limits
  acceleration_time: 0.25         # s from rest to that speed: acceleration limit = speed / this
  jerk_time: 0.05                 # s from 0 to that acceleration: jerk limit = acceleration / this
