# Drive train of the LR Mate 200iD/7L: the diagonal matrices of eqs. (2.1)-(2.2), one entry per
# joint, joint_1 first. FANUC does not publish these: every value here is CHOSEN to be plausible
# for a 7 kg-payload arm with harmonic/cycloid reducers and alpha-i servo motors, and kept in this
# one file that the controller, the emulator and Python all read.
#
# units: gear_ratio [-] (motor turns per joint turn); motor_inertia [kg m^2] at the motor;
# joint_stiffness [N m/rad] and joint_damping [N m s/rad] at the joint; link_viscous
# [N m s/rad] and link_coulomb [N m] at the joint; motor_viscous [N m s/rad] and motor_coulomb
# [N m] at the motor; motor_torque_limit [N m] peak at the motor; encoder_counts_per_rev [-].
gear_ratio:             [120.0, 120.0, 100.0, 80.0, 80.0, 50.0]
motor_inertia:          [1.3e-4, 1.3e-4, 5.0e-5, 1.2e-5, 1.2e-5, 1.2e-5]
# Joint stiffness follows the reducer sizes such an arm carries: cycloid reducers on J1-J2,
# harmonic drives of falling size on J3-J6 (about 2e4 down to 3e3 N m/rad). The wrist's modes lie
# at 150-250 Hz with the tool mounted, which the emulator resolves with 0.5 ms physics steps.
joint_stiffness:        [6.0e4, 6.0e4, 2.0e4, 6.0e3, 6.0e3, 3.0e3]
joint_damping:          [30.0, 30.0, 12.0, 3.0, 3.0, 1.0]
link_viscous:           [1.5, 1.5, 0.8, 0.3, 0.3, 0.2]
link_coulomb:           [2.0, 2.0, 1.2, 0.5, 0.5, 0.3]
motor_viscous:          [1.0e-4, 1.0e-4, 6.0e-5, 2.0e-5, 2.0e-5, 2.0e-5]
motor_coulomb:          [0.020, 0.020, 0.012, 0.006, 0.006, 0.004]
motor_torque_limit:     [2.4, 2.4, 1.2, 0.55, 0.55, 0.40]
encoder_counts_per_rev: [1048576, 1048576, 1048576, 1048576, 1048576, 1048576]
