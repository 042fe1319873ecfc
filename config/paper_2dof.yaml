# The paper's 2-DOF study (Sec. 5, Table 1), in the ROS 2 parameter-file layout.
# Every value the paper does not give is marked "ours" with the reason; see docs/paper_gaps.md.
/**:
  ros__parameters:
    controllers: [smc, t2f_sfosmc, aismc, adbsmc]  # the order of Table 2
    control_dt: 0.001        # s; ours: the paper gives no sampling time (1 kHz as on the Panda)
    n_substeps: 4            # RK4 sub-steps per control period (plant accuracy; ours)
    duration: 20.0           # s; ours: the paper gives no horizon (the reference has a 24 s period)
    settle_from: 5.0         # s; ours: start of the "settled" metrics window (convergence takes ~2 s)
    q0: [1.0, 0.1]           # rad, initial state (Sec. 5.1)
    dq0: [0.0, 0.1]          # rad/s (Sec. 5.1)
    plant_scale: 1.2         # true M, C, G = 1.2 x the controllers' nominal model ("M0 = 0.2 M": ours, the plant carries it)
    w_scale: 1.0             # Case One's w(q) as printed (Sec. 5.1)
    random_std: [0.5, 0.5]   # N·m, std of the seeded random torque added in both cases (ours: "random disturbance")
    random_bandwidth: 5.0    # Hz, its cut-off (ours)
    random_seed: 7
    case_two_step: [15.0, 15.0]  # N·m from case_two_t_on on both joints (Case Two: "15 Nm suddenly added at 1.3 s")
    case_two_t_on: 1.3       # s
    # Which gain ADBSMC's observer gets: table1 (adbsmc.X_inv below, Table 1's; default), lmi (Eq. 18 solved
    # with cvxpy: `adbsmc observer-gain --robot twolink`, docs/observer_gain.md) or bandwidth
    # (observer_bandwidth * diag(M(q0)), the Panda's rule).
    observer_gain: table1
    observer_bandwidth: 50.0 # rad/s, used by observer_gain: bandwidth

    # ADBSMC: Table 1 as printed. K_hat0 is not given (ours).
    adbsmc:
      alpha: [18.0, 20.0]
      beta: [7.0, 7.0]
      gamma1: 1.1
      gamma2: 1.01
      c: [10.0, 5.0]
      k: 0.03
      a: 0.1
      delta: 0.01
      epsilon: [18.0, 20.0, 22.0]
      K_hat0: [0.1, 0.1, 0.1]
      observer: true
      X_inv: [125.0, 212.77]   # 1 / rho_bar (Table 1: diag{0.008, 0.0047})

    # Baselines: reconstructed standard forms (CONTROL_LAWS.md). Shared with ADBSMC's sliding part:
    # the linear reaching gain c and the boundary layer (phi = delta). The rest is tuned from the
    # standard design rules (docs/baselines.md), not to make any controller win.
    smc:
      lam: [5.0, 5.0]
      c: [10.0, 5.0]
      K: [90.0, 10.0]          # design rule: K_i >= max_q |(M^-1 w(q))_i| (77, 4 rad/s^2) + margin for the random part and the 20 % model error
      # Not the shared 0.01: at 1 kHz a boundary layer needs K dt / phi <= 1 or it chatters (with
      # phi = 0.01, K dt / phi = 9 and the torque jumps by 38 N·m per step on joint 1, measured).
      # phi = 0.1 >= K_max dt = 0.09 is the smallest layer this K allows (docs/baselines.md).
      phi: 0.1
    aismc:
      K_D: [10.0, 10.0]
      K_P: [25.0, 25.0]
      c: [10.0, 5.0]
      phi: 0.1                 # same rule as SMC: K_max dt / phi <= 1 (with phi = 0.01 and K_max = 500 the
                               # torque jumped by 83-147 N·m per step, measured)
      gamma: [200.0, 200.0]
      sigma: 0.0
      dead_zone: 0.001
      K0: [1.0, 1.0]
      K_max: 100.0             # = phi / dt: the largest adaptive gain this layer holds without chattering
    t2f_sfosmc:
      lambda1: [5.0, 5.0]
      lambda2: [2.0, 2.0]
      mu: 0.5
      memory: 300
      sample_dt: 0.001         # s, h of the Grünwald–Letnikov sum = the control period
      k_s: [10.0, 5.0]
      phi: 0.01
      K_levels: [5.0, 30.0, 90.0]   # big-|s| level = the SMC bound-based gain; small/medium levels reduce chattering near s = 0
      s_centers: [0.0, 0.05, 0.2]
      sigma_lower: 0.03
      sigma_upper: 0.06
