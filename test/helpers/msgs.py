"""Messages the tests build by hand (rclpy's types): one JointState builder for every test."""


def joint_state(names, t_ns: int, position, velocity=(), effort=(), frame_id: str = ""):
    """A sensor_msgs/JointState stamped at ``t_ns`` (sec, nanosec) with the arrays as given (floats, any
    lengths: bad-input tests send mismatched ones)."""
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    m.header.frame_id = frame_id
    m.name = list(names)
    m.position = [float(x) for x in position]
    m.velocity = [float(x) for x in velocity]
    m.effort = [float(x) for x in effort]
    return m
