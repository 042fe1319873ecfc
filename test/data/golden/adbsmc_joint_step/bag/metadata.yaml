rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    adbsmc.repeats_skipped: '{"/adbsmc_controller/internals": 0, "/adbsmc_controller/reference":
      0, "/adbsmc_controller/virtual_disturbance": 0, "/clock": 43, "/diagnostics":
      301, "/effort_controller/commands": 0, "/joint_states": 43, "/mujoco_bridge/disturbance_torque":
      43, "/mujoco_bridge/disturbance_wrench": 0, "/mujoco_bridge/external_torque_truth":
      43}'
  duration:
    nanoseconds: 3299000000
  files:
  - duration:
      nanoseconds: 3299000000
    message_count: 6600
    path: bag.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 6600
  relative_file_paths:
  - bag.mcap
  ros_distro: jazzy
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 3300
    topic_metadata:
      name: /joint_states
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 3300
    topic_metadata:
      name: /effort_controller/commands
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  version: 9
