"""adbsmc_ros: ADBSMC with a nonlinear disturbance observer for the Franka Panda over ROS 2 Jazzy."""
__version__ = "0.1.0"
