# ros2_control forward effort controller for franka_ros2 (fer), spawned by launch/hardware.launch.py:
#   ros2 run controller_manager spawner effort_controller \
#     --controller-type forward_command_controller/ForwardCommandController --param-file <this file>
# It subscribes /effort_controller/commands (std_msgs/Float64MultiArray, torques WITHOUT gravity, this
# joint order) and holds the last command with no timeout: our controller's watchdog ramps to 0.
effort_controller:
  ros__parameters:
    joints: [fer_joint1, fer_joint2, fer_joint3, fer_joint4, fer_joint5, fer_joint6, fer_joint7]
    interface_name: effort
