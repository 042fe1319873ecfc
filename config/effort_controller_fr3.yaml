# ros2_control forward effort controller for franka_ros2 (fr3), spawned by launch/hardware.launch.py:
#   ros2 run controller_manager spawner effort_controller \
#     --controller-type forward_command_controller/ForwardCommandController --param-file <this file>
# It subscribes /effort_controller/commands (std_msgs/Float64MultiArray, torques WITHOUT gravity, this
# joint order) and holds the last command with no timeout: our controller's watchdog ramps to 0.
effort_controller:
  ros__parameters:
    joints: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    interface_name: effort
