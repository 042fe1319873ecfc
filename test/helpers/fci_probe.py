"""A small rclpy helper for the fci_bridge tests, run inside franka-sim's network namespace.

    fci_probe.py record OUT.json     record /joint_states, the controller's reference and /diagnostics
                                     until SIGINT/SIGTERM, then write OUT.json
    fci_probe.py call SERVICE        call a std_srvs/Trigger service, print {"success", "message"}
    fci_probe.py publish TOPIC JSON [COUNT]   publish std_msgs/Float64MultiArray(JSON list) COUNT times
    fci_probe.py wait_clock SECONDS  exit 0 once /clock (the bridge's robot time) advanced SECONDS past
                                     the first tick this probe received: a wait in robot time, whatever
                                     the machine's load (a test bounds it in wall time only as a hang guard)

Values that are not finite are written as null in the JSON (so a NaN that reached a message shows).
"""
from __future__ import annotations

import json
import math
import signal
import sys
import time


def _finite_or_none(values):
    return [float(v) if math.isfinite(v) else None for v in values]


def record(out: str) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("fci_probe")
    deep = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    # what fci_bridge's loop publishes is best effort (adbsmc_ros/ros/qos.py): a reliable reader would not match
    loop = QoSProfile(depth=10000, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
    data = {"state": [], "reference": [], "diagnostics": [], "internals": [], "written": []}

    def stamp(msg):
        return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    node.create_subscription(JointState, "/joint_states", lambda m: data["state"].append(
        [stamp(m), list(m.name), _finite_or_none(m.position), _finite_or_none(m.velocity),
         _finite_or_none(m.effort)]), loop)
    node.create_subscription(JointState, "/adbsmc_controller/reference", lambda m: data["reference"].append(
        [stamp(m), _finite_or_none(m.position)]), deep)
    node.create_subscription(JointState, "/fci_bridge/commanded_torque", lambda m: data["written"].append(
        [stamp(m), _finite_or_none(m.effort)]), loop)
    node.create_subscription(JointState, "/adbsmc_controller/internals", lambda m: data["internals"].append(
        [stamp(m), list(m.name), _finite_or_none(m.position)]), deep)
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: data["diagnostics"].extend(
        [{"stamp": stamp(m), "name": s.name, "message": s.message, **{kv.key: kv.value for kv in s.values}}
         for s in m.status]), loop)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *a: stop.append(1))
    print("recording", flush=True)
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:  # drain
        rclpy.spin_once(node, timeout_sec=0.01)
    with open(out + ".tmp", "w") as fh:
        json.dump(data, fh)
    import os

    os.replace(out + ".tmp", out)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def call(service: str) -> int:
    import rclpy
    from std_srvs.srv import Trigger

    rclpy.init()
    node = rclpy.create_node("fci_probe_call")
    cli = node.create_client(Trigger, service)
    if not cli.wait_for_service(timeout_sec=20.0):
        print(json.dumps({"success": False, "message": f"{service} not available"}))
        return 1
    fut = cli.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, fut, timeout_sec=30.0)
    res = fut.result()
    print(json.dumps({"success": bool(res.success), "message": res.message} if res else
                     {"success": False, "message": "no answer"}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def publish(topic: str, values: str, count: int) -> int:
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("fci_probe_pub")
    pub = node.create_publisher(Float64MultiArray, topic, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST))
    t_end = time.monotonic() + 20.0
    while pub.get_subscription_count() == 0 and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    msg = Float64MultiArray()
    msg.data = [float(v) for v in json.loads(values.replace("nan", "NaN"), parse_constant=float)]
    for _ in range(count):
        pub.publish(msg)
        rclpy.spin_once(node, timeout_sec=0.002)
    time.sleep(0.2)
    print(json.dumps({"published": count, "subscribers": pub.get_subscription_count()}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def wait_clock(seconds: float) -> int:
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    rclpy.init()
    node = rclpy.create_node("fci_probe_clock")
    seen = []

    def on_clock(m):
        t = m.clock.sec + 1e-9 * m.clock.nanosec
        if not seen:
            seen.append(t)
        if len(seen) == 1 and t >= seen[0] + seconds:
            seen.append(t)

    node.create_subscription(Clock, "/clock", on_clock, QoSProfile(  # fci_bridge's /clock is best effort
        depth=10, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST))
    print("waiting", flush=True)
    while len(seen) < 2:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"from": seen[0], "to": seen[1]}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "record":
        sys.exit(record(sys.argv[2]))
    if cmd == "call":
        sys.exit(call(sys.argv[2]))
    if cmd == "publish":
        sys.exit(publish(sys.argv[2], sys.argv[3], int(sys.argv[4]) if len(sys.argv) > 4 else 1))
    if cmd == "wait_clock":
        sys.exit(wait_clock(float(sys.argv[2])))
    sys.exit(f"unknown command {cmd!r}")
