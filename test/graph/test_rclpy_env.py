"""The installed ROS 2 wheels really work: rclpy initialises, a node publishes and receives."""
import os
import time

import pytest

from adbsmc_ros.graph.supervisor import reserve_domain_id


def test_rclpy_node_pub_sub_roundtrip():
    rclpy = pytest.importorskip("rclpy")
    from std_msgs.msg import Float64MultiArray

    ctx = rclpy.context.Context()
    # A domain reserved host-wide (the same lock files as Graph) and localhost-only discovery, so that
    # parallel runs and concurrent graphs don't see each other.
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain_id, lock = reserve_domain_id()
    try:
        rclpy.init(context=ctx, domain_id=domain_id)
    except BaseException:
        lock.release()
        raise
    try:
        node = rclpy.create_node("adbsmc_env_check", context=ctx)
        assert node.get_name() == "adbsmc_env_check"
        got = []
        node.create_subscription(Float64MultiArray, "env_check", lambda m: got.append(list(m.data)), 10)
        pub = node.create_publisher(Float64MultiArray, "env_check", 10)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        deadline = time.monotonic() + 120.0  # bounds the wait for discovery on a loaded 2-core machine
        while not got and time.monotonic() < deadline:
            pub.publish(Float64MultiArray(data=[1.0, 2.0]))
            ex.spin_once(timeout_sec=0.05)
        assert got, "no message of our own publisher came back within 120 s (discovery never matched)"
        assert got[0] == [1.0, 2.0]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        lock.release()
