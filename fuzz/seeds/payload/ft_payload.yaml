# F/T sensor payload identification (thesis eqs. 3.14-3.20)
gravity_force: [0.012, -0.034, -5.6008999999999998]  # f_P, base frame, N
mass: 0.57093000000000005  # kg, |f_P| / g
com: [0.001, -0.002, 0.041000000000000002]  # r_P, sensor frame, m
force_bias: [0.5, -0.29999999999999999, 1.2]  # f_B, sensor frame, N
torque_bias: [0.01, 0.02, -0.0050000000000000001]  # tau_B, sensor frame, N.m
force_residual_rms: 0.021000000000000001  # N
torque_residual_rms: 0.0011000000000000001  # N.m
poses: 12
