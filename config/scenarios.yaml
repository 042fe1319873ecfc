# Disturbance scenarios of the Panda experiment (paper Sec. 6), ROS 2 parameter-file layout.
# One section per scenario; adbsmc_ros.core.scenarios.load_scenario reads it (unknown keys are errors).
# All are ours where the paper is silent (it only says "random disturbance", "2 Nm at the joint positions
# at 3.1 s" and "a sudden impulse ... at 3.1 s, represented by a 10 N impact"). Sizes: docs/panda_experiments.md.
# Joint torques [N·m] are sampled at the control instants (zero-order hold over each 1 ms period).
/**:
  ros__parameters:
    random:                       # seeded band-limited joint torques (RandomTorque)
      duration: 8.0               # s
      settle_from: 1.0            # s: after the reference's 1 s ramp-in
      seed: 1
      random_std: [0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1]   # N·m: ~1 % of tau_max on joints 1-4, 0.8 % on 5-7
      random_bandwidth: 5.0       # Hz, first-order cut-off
    joint_step:                   # "an external disturbance of 2 Nm at the joint positions at 3.1 s" + random
      duration: 8.0
      settle_from: 1.0
      seed: 1
      random_std: [0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1]
      random_bandwidth: 5.0
      step_torque: [2.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # N·m on joints 1 and 2, held from step_t_on
      step_t_on: 3.1              # s
    impact:                       # "a sudden impulse ... represented by a 10 N impact" at 3.1 s + random
      duration: 8.0
      settle_from: 1.0
      seed: 1
      random_std: [0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1]
      random_bandwidth: 5.0
      impact_body: panda_hand     # MuJoCo body; the force acts at its frame origin
      impact_force: 10.0          # N, peak of a half-sine pulse
      impact_direction: [1.0, 1.0, 0.0]  # world frame, normalised: horizontal, 45 deg between x and y
                                         # (at home J^T F = 2.17, 1.82 N·m on joints 1, 2)
      impact_t_on: 3.1            # s
      impact_duration: 0.05       # s, half-sine length (a short knock)
    w_q:                          # the paper's state-dependent w(q) on joints 1-2, scaled for the Panda, + random
      duration: 8.0
      settle_from: 1.0
      seed: 1
      random_std: [0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1]
      random_bandwidth: 5.0
      w_scale: 0.1                # w1 = s 2g (cos q1 + cos(q1+q2)), w2 = s 2g cos(q1+q2): 1.96 N·m per term
                                  # (the paper's 19.6 N·m on a 1 kg arm would be ~ the Panda's own gravity load)
      w_g: 9.81                   # m/s^2
