# One parameter file for the whole simulation graph: give it to every node with
#   --ros-args --params-file config/graph.yaml
# rcl hands each node its own section (by node name) plus /** (shared by all). A node ignores shared
# (/**) keys it does not use (logged), and rejects unknown keys in its own section (exit 2, naming them).
# Every key below is documented in docs/parameters.md.
/**:
  ros__parameters:
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    control_dt: 0.001          # s

mujoco_bridge:
  ros__parameters:
    timing: lockstep
    duration: 8.0              # s of sim time, then exit 0
    command_reliability: reliable
    lockstep_wait_disturbance: true
    diagnostics_period: 0.05   # s

adbsmc_controller:
  ros__parameters:
    use_sim_time: true
    controller: adbsmc
    state_reliability: reliable
    smooth_start_rate: 900.0   # N·m/s
    max_start_error: 0.2       # rad
    # gains override config/panda.yaml's, e.g.
    adbsmc:
      beta: [7.0, 7.0, 7.0, 7.0, 7.0, 7.0, 7.0]

disturbance_injector:
  ros__parameters:
    use_sim_time: true
    scenario: impact
    target: bridge
    warn_period: 2.0           # s

bag_recorder:
  ros__parameters:
    path: out/graph_bag
