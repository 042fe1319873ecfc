"""Control core: numpy and Pinocchio only (no rclpy, no MuJoCo)."""
