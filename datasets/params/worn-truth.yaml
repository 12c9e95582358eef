dual_worm_joint:
  ros__parameters:
    plant:
      J_theta: 0.062833
      J_alpha: 0.002855
      J_beta: 0.002855
      C_theta: 0.005
      C_alpha: 0.0013
      C_beta: 0.0012
      r_theta: 0.025
      r_alpha: 0.0065
      r_beta: 0.0065
      gamma: 0.05236
      mu_s_alpha: 0.15
      mu_s_beta: 0.176
      mu_d_alpha: 0.125
      mu_d_beta: 0.154
      epsilon: 0.001
      backlash: 0.004
      end_float_compliance: 4.0e-05
      link_compliance: 0.0
    controller:
      rate_hz: 600.0
      K_u: 0.01
      alpha_unwinding:
        Kp: 5000.0
        Ki: 1000.0
        Kd: 100.0
      beta_unwinding:
        Kp: 5000.0
        Ki: 1000.0
        Kd: 100.0
      follower_torque: 0.15
      hold_torque: 0.02
      torque_limit: 0.4
    calibration:
      note: truth of the simulated worn joint (calib.sim.examples)
