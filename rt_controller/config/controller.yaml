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
  force_gain: 0.001               # m/(N s): admittance on the force-controlled tool axes x, y, z
  torque_gain: 0.1                # rad/(N m s): the same on the moment axes (a peg's attitude: 0.1 N m turns it 0.6 deg/s)
  pose_gain: 20.0                 # 1/s: pull of the reference back onto its path
  # s, low-pass on the wrench the skill model reads. The models are learned from wrenches averaged
  # over 10 ms bins; unfiltered, the correction closes a fast loop through the payload's inertia
  # (measured with a learned peg-in-hole model: the arm shakes for 0.005 and 0.01, not for 0.05).
  skill_filter: 0.05

stream:                           # MODE_STREAM: TELEOP_TARGET through the per-joint generator
  speed_fraction: 0.25            # of the URDF joint speed limits
  acceleration_time: 0.25         # s from rest to that speed: acceleration limit = speed / this
  jerk_time: 0.05                 # s from 0 to that acceleration: jerk limit = acceleration / this
  limit_margin: 0.03              # rad: the generator brakes for the joint limits this far inside: the
                                  # servo follows a reference braking at the stream's acceleration up to
                                  # ~15 mrad behind (10 mrad let joint 5 pass its URDF limit by 4.6 mrad)

# MODE_LQ_TRACKING (thesis Fig. 3.5, (3.4)-(3.9)): per joint the double integrator x = [q, qd],
# u = qdd, the LQ gain of the stationary Riccati solution (solved once at start), u* = -K e on the
# streamed target; the reference integrates u* and the servo's model feedforward makes it (3.9).
# CHOSEN: closed-loop poles of the double integrator at w_n = (q/r)^(1/4) = 30 rad/s (4.8 Hz) with
# damping 1 (velocity weight 2 w_n^2 r): half the servo's 60 rad/s, so the servo follows the
# reference it makes (0.2-0.6 mrad RMS in the emulator's imitation); a 0.5 Hz human motion is then
# tracked to (w/w_n)^2 = 1.1 % of its amplitude with the velocity feedforward, and a large error
# closes at catch_up_speed without overshoot. Faster poles (45 rad/s) hit the motor torque limit in
# the imitation for no gain, slower ones (20 rad/s) lag. acceleration_limit: the imitation's person
# asks for more than 15 rad/s^2 a fifth of the time; J3 40 (60 hits the torque limit); J2, which
# carries the arm against gravity, 25: the same RMS as 40 within the run-to-run spread, peak
# 212 N m instead of 235 of its motor's 2.4 N m * 120 = 288 N m at the joint.
lq_tracking:
  position_weight: [810000, 810000, 810000, 810000, 810000, 810000]   # Q_q, (rad/s^2)^2 per rad^2 with R = 1
  velocity_weight: [1800, 1800, 1800, 1800, 1800, 1800]               # Q_qd: 2 w_n^2 -> damping 1
  acceleration_weight: [1, 1, 1, 1, 1, 1]                              # R on u = qdd
  acceleration_limit: [40, 25, 40, 30, 30, 30]                         # rad/s^2, |u*|
  velocity_fraction: 0.5          # of the URDF speed limits, |qd_ref|
  catch_up_speed: 1.0             # rad/s: a large error (stream resumed, target jump) closes at this
  track_velocity: true            # desired velocity = the target's qd (false: 0, the thesis's (3.6))
  # s: desired q = target q + qd * min(age, this). 0: the imitation's predicted velocities are too
  # noisy to extrapolate on (RMS 0.024 / 0.053 rad with 0.1, 0.021 / 0.043 without); a stream with
  # exact velocities (a jog device) tracks better with 0.1. Rechecked offline on two recorded
  # imitation traces after the estimator's changes (35e1b7c): 0.01 and 0.02 s are worse too (J2/J3
  # 0.0145 / 0.0338 rad with 0, 0.0159 / 0.0378 with 0.01, 0.0178 / 0.0414 with 0.02); with the
  # constant-jerk predictor (f30b2e1) 0.0137 / 0.0314 with 0, 0.0147 / 0.0342 with 0.01, 0.017 / 0.038 with 0.033.
  max_extrapolation: 0.0
  limit_margin: 0.02              # rad inside the joint limits for the desired q
