<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>adbsmc_ros</name>
  <version>0.1.0</version>
  <description>
    ADBSMC (adaptive dynamic-boundary sliding-mode control with a nonlinear disturbance observer)
    for the Franka Panda and FR3 over ROS 2 Jazzy: controller node, baselines, a MuJoCo bridge that
    behaves like the Franka Control Interface torque loop, fci_bridge (pylibfranka, FR3), a disturbance
    injector, bags and reports.
  </description>
  <maintainer email="dev@adbsmc-ros.invalid">adbsmc_ros developers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Not in rosdep's Debian set on every platform: installed with pip (requirements.txt, pinned in
       constraints.txt). rosdep: skip them (rosdep option skip-keys, docs/hardware.md):
       "example-robot-data python3-mujoco-pip python3-rosbags-pip python3-pylibfranka-pip python3-mcap-pip"
       (example-robot-data has no rosdep key). -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>example-robot-data</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- fci_bridge: Franka's libfranka Python bindings (FR3) -->
  <exec_depend>python3-pylibfranka-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-mcap-pip</test_depend>
  <test_depend>ament_index_python</test_depend>
  <!-- franka-sim (the fci_bridge tests' peer) lives in its own venv: make franka-sim -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
