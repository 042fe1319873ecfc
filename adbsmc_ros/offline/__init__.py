"""The offline runners (no ROS graph): closed loops stepped in-process."""
