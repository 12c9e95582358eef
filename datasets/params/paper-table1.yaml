# The paper's Table 1 (nominal plant parameters) and Table 2 (controller gains),
# as docs/model.md tabulates them, in the docs/data.md controller parameter-file layout.
# Rigid mesh as in the paper: backlash, end_float_compliance, link_compliance = 0.
# rate_hz and torque_limit are the paper's hardware (section 5); follower_torque
# 0.15 N m follows docs/model.md's simulation facts; hold_torque 0.02 N m is ours.
dual_worm_joint:
  ros__parameters:
    plant:
      J_theta: 0.062833
      J_alpha: 0.002855
      J_beta: 0.002855
      C_theta: 0.005
      C_alpha: 0.001
      C_beta: 0.001
      r_theta: 0.025
      r_alpha: 0.0065
      r_beta: 0.0065
      gamma: 0.05236
      mu_s_alpha: 0.12
      mu_s_beta: 0.16
      mu_d_alpha: 0.10
      mu_d_beta: 0.14
      epsilon: 0.001
      backlash: 0.0
      end_float_compliance: 0.0
      link_compliance: 0.0
    controller:
      rate_hz: 600.0
      K_u: 0.01
      alpha_unwinding: {Kp: 5000.0, Ki: 1000.0, Kd: 100.0}
      beta_unwinding: {Kp: 5000.0, Ki: 1000.0, Kd: 100.0}
      follower_torque: 0.15
      hold_torque: 0.02
      torque_limit: 0.4
    calibration:
      created: "2026-12-13T10:26:18Z"
      tool_version: "0.1.0"
