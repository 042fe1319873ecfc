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


#: the Panda's (and FR3's) home pose [rad]: config/panda.yaml reference.q0
HOME = (0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397)


def home_state(k: int, names=None, q=None, n=None):
    """State ``k`` (stamp k ms) at ``q`` (default: home, fingers 0.04 m for names beyond 7) at rest, its arrays
    as array.array('d') (rclpy's fast path); ``n``: the arrays' length (a bad state has fewer than names)."""
    import array

    from sensor_msgs.msg import JointState

    from adbsmc_ros.core.models import PANDA_ARM_JOINTS

    names = list(PANDA_ARM_JOINTS if names is None else names)
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    m = len(names) if n is None else n
    pos = list(HOME) + [0.04] * (len(names) - 7) if q is None else list(q)
    msg.name = names
    msg.position = array.array("d", pos[:m])
    msg.velocity = array.array("d", [0.0] * m)
    msg.effort = array.array("d", [0.0] * m)
    return msg
