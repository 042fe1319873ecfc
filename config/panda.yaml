# The paper's Panda experiment (Sec. 6, Table 3, Figs. 10-13), in the ROS 2 parameter-file layout.
# Read by adbsmc_ros.core.config.load_panda_setup (offline runner, compare) and the nodes.
# Every value the paper does not give is marked "ours" with the reason; see docs/panda_experiments.md.
/**:
  ros__parameters:
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    robot_adds_gravity: true   # FCI adds G(q) from its own model: commands exclude gravity
    control_dt: 0.001          # s, FCI's 1 kHz torque loop
    controllers: [smc, t2f_sfosmc, aismc, adbsmc, impedance, impedance_ed, ctpd]  # Table 3's order, then the Franka-user baselines

    # Observer gain rule (ours; Table 1's X_inv = 1/rho_bar does not transfer to the Panda, PAPER_NOTES.md):
    #   X_inv = observer_bandwidth * diag(M(reference.q0)),  so L = X_inv M^-1 ~ observer_bandwidth * I near home.
    # At home with 50 rad/s: eig(L) = 25.6, 27.5, 48.5, 59.8, 63.5, 159, 195 rad/s (max * control_dt = 0.19).
    # When observer_bandwidth > 0 the rule is computed at start (PinocchioModel) and REPLACES adbsmc.X_inv;
    # 0 uses adbsmc.X_inv as written below (which is the rule's result at home with 50 rad/s, rounded).
    observer_bandwidth: 50.0   # rad/s
    # Which gain ADBSMC's observer gets: bandwidth (the rule above; default), lmi (Eq. 18 solved with cvxpy:
    # `adbsmc observer-gain --robot panda`, docs/observer_gain.md) or table1 (Table 1's 1/rho_bar; diverges here).
    observer_gain: bandwidth

    # Reference (ours: the paper does not give the Panda trajectory). JointSinusoid: joints 1-2 swing
    # +-0.2 rad about the home pose with a 4 s period; the others hold home. A 1 s quintic ramp-in makes
    # q_d, dq_d, ddq_d start at (home, 0, 0): the arm starts on the reference, at rest, and the first torque is 0.
    reference:
      q0: [0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397]  # home [rad]
      amplitude: [0.2, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]  # rad (peak speed 0.31 rad/s, peak accel. 0.49 rad/s^2)
      period: 4.0                                       # s
      phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]        # rad
      ramp: 1.0                                         # s

    # ADBSMC: Table 1 ("parameters consistent with the simulated ones", Sec. 6), extended to 7 joints.
    # Extension rule (ours): joint 1 takes Table 1's joint 1, joints 2-7 take Table 1's joint 2.
    # Why: the law acts in acceleration units (tau = ... + M tau_adp, Eqs. 28-30), so alpha, beta, c are
    # closed-loop rates independent of the link inertia and transfer unchanged; joint 2 (the distal
    # joint of the 2-DOF arm) is the pattern for the distal joints. Scalars (gamma1, gamma2, k, a, delta,
    # epsilon) are Table 1's. K_hat0 is not given (ours).
    adbsmc:
      alpha: [18.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0]
      beta: [7.0, 7.0, 7.0, 7.0, 7.0, 7.0, 7.0]
      gamma1: 1.1
      gamma2: 1.01
      c: [10.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
      k: 0.03
      a: 0.1
      delta: 0.01
      epsilon: [18.0, 20.0, 22.0]
      K_hat0: [0.1, 0.1, 0.1]
      observer: true
      X_inv: [26.5025, 77.6765, 49.2201, 47.8056, 2.1691, 2.7129, 0.3342]  # = 50 * diag(M(home)); see the rule above

    # Baselines: reconstructed standard forms (CONTROL_LAWS.md), 7 joints. Shared with ADBSMC's sliding
    # part: the linear reaching gain c (per joint, as above) and the boundary layer phi = delta = 0.01.
    # Switching gains: inside the boundary layer K sat(s/phi) is a linear gain K/phi on s; with the 1 ms
    # zero-order hold the discrete loop s+ = (1 - dt (c + K/phi)) s is well damped for dt (c + K/phi) <= 1,
    # so K <= phi (1/dt - c) = 9.9 rad/s^2 (joint 1). We take K = 9 (the largest gain that does not
    # chatter), which covers the random disturbance's joint-1/2 accelerations (std ~1-2 rad/s^2). Not detuned:
    # larger K with this shared phi chatters against FCI's 1 N·m/ms rate bound.
    smc:
      lam: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]      # 1/s, surface slope (as the 2-DOF study)
      c: [10.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
      K: [9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0]
      phi: 0.01
    aismc:
      K_D: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]  # 1/s   } e-dynamics s^2 + K_D s + K_P: double pole at -5 (as the 2-DOF study)
      K_P: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0]  # 1/s^2 }
      c: [10.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
      phi: 0.01
      gamma: [200.0, 200.0, 200.0, 200.0, 200.0, 200.0, 200.0]
      sigma: 0.0
      dead_zone: 0.001
      K0: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
      K_max: 9.0       # the same discrete bound as SMC's K (adaptation beyond it only chatters)
    t2f_sfosmc:
      lambda1: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
      lambda2: [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
      mu: 0.5
      memory: 300
      sample_dt: 0.001         # s, h of the Grünwald–Letnikov sum = the control period
      k_s: [10.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
      phi: 0.01
      K_levels: [1.0, 4.0, 9.0]   # big-|s| level = SMC's K; small/medium levels reduce chattering near s = 0
      s_centers: [0.0, 0.05, 0.2]
      sigma_lower: 0.03
      sigma_upper: 0.06
    # What a Franka user would pick: libfranka's joint-impedance example gains (its defaults).
    impedance:
      K: [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
      D: [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0]
      damp_relative: false   # libfranka's example form: damps q̇ (lags a moving reference)
    # The same gains damping the error rate q̇ − q̇_d (the stronger form on a moving reference; docs/baselines.md).
    impedance_ed:
      K: [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
      D: [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0]
    # Computed-torque PD: omega_n = 10 rad/s, zeta = 1 on every joint (textbook choice, ours).
    ctpd:
      Kp: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0]
      Kd: [20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0]
