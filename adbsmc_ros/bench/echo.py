"""The middleware's floor: a bare two-process rclpy ping-pong with our nodes' messages, QoS and executor.

::

    python -m adbsmc_ros.bench.echo pong
    python -m adbsmc_ros.bench.echo ping --seconds 10 --out echo.json

``ping`` plays the bridge (a 7-joint JointState every 1 ms, reliable writer), ``pong`` the controller
with nothing to compute (best-effort depth-1 reader, a Float64MultiArray answer); both spin an
EventsExecutor. The JSON holds the round trips' percentiles, the fraction under 1 ms (``on_time``) and
the measured window (for the CPU accounting). Nothing of our code runs in the loop: this is what ROS 2,
Python and the machine allow. docs/speed.md.
"""
from __future__ import annotations

import argparse
import array
import json
import sys
import time

__all__ = ["main"]

STATE_TOPIC = "/echo/joint_states"
COMMAND_TOPIC = "/echo/commands"
N_JOINTS = 7
WARMUP = 500           # pings discarded (discovery, first allocations)
ANSWER_TIMEOUT = 0.02  # s: a ping without an answer by then is lost


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
    return reliable, best_effort


def _executor(kind: str):
    """``events``: rclpy's EventsExecutor (our nodes'); ``single``: SingleThreadedExecutor (to compare)."""
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


def _pong(executor: str = "events") -> int:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    node = Node("echo_pong")
    reliable, best_effort = _qos()
    out = Float64MultiArray()
    out.data = array.array("d", [0.0] * N_JOINTS)
    pub = node.create_publisher(Float64MultiArray, COMMAND_TOPIC, reliable)

    def on_state(msg):
        out.data[0] = msg.position[0]  # the ping's sequence number travels back
        pub.publish(out)

    node.create_subscription(JointState, STATE_TOPIC, on_state, best_effort)
    ex = _executor(executor)
    ex.add_node(node)
    print("pong: ready", flush=True)
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    return 0


def _ping(seconds: float, out_path: str, period: float = 0.001, executor: str = "events") -> int:
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    node = Node("echo_ping")
    reliable, best_effort = _qos()
    msg = JointState()
    msg.name = [f"joint{i}" for i in range(1, N_JOINTS + 1)]
    for f in ("position", "velocity", "effort"):
        setattr(msg, f, array.array("d", [0.0] * N_JOINTS))
    pub = node.create_publisher(JointState, STATE_TOPIC, reliable)
    got = [-1.0, 0]  # sequence number of the last answer, its receive time

    def on_answer(m):
        got[0] = m.data[0]
        got[1] = time.perf_counter_ns()

    node.create_subscription(Float64MultiArray, COMMAND_TOPIC, on_answer, best_effort)
    ex = _executor(executor)
    ex.add_node(node)
    spin_once = ex.spin_once
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() < 1 or node.count_publishers(COMMAND_TOPIC) < 1:
        spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            print("ping: no pong within 60 s", file=sys.stderr, flush=True)
            return 1
    n = WARMUP + int(round(seconds / period))
    rtt = array.array("q")
    lost = 0
    t0 = time.perf_counter()
    t_first = t_last = None  # the measured window: from the first ping after the warm-up to the last answer
    for k in range(n):
        target = t0 + k * period
        while True:  # wait for the 1 kHz tick, serving callbacks meanwhile
            left = target - time.perf_counter()
            if left <= 0.0:
                break
            spin_once(timeout_sec=left)
        seq = float(k)
        msg.position[0] = seq
        t_pub = time.perf_counter_ns()
        if k == WARMUP:
            t_first = t_pub
        pub.publish(msg)
        t_end = t_pub + int(ANSWER_TIMEOUT * 1e9)
        while got[0] != seq:
            left = (t_end - time.perf_counter_ns()) * 1e-9
            if left <= 0.0:
                break
            spin_once(timeout_sec=left)
        if k < WARMUP:
            continue
        t_last = time.perf_counter_ns()
        if got[0] == seq:
            rtt.append(got[1] - t_pub)
        else:
            lost += 1
        if k % 2000 == 0:
            print(f"ping: {k - WARMUP} / {n - WARMUP}", flush=True)
    pings = n - WARMUP
    on_time = sum(1 for r in rtt if r < 1_000_000) / pings
    with open(out_path, "w", encoding="utf-8") as fh:
        json.dump({"pings": pings, "answered": len(rtt), "lost": lost, "on_time": on_time,
                   "period_s": period, "executor": executor, "t_first_ns": t_first, "t_last_ns": t_last,
                   "rtt_ns": list(rtt)}, fh)
    print(f"ping: done, {len(rtt)} answers, {lost} lost, on time {on_time:.4f}", flush=True)
    return 0


def main(argv=None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    ap = argparse.ArgumentParser(prog="echo", description=__doc__.split("\n\n")[0])
    ap.add_argument("role", choices=("ping", "pong"))
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--out", default="echo.json")
    ap.add_argument("--executor", choices=("events", "single"), default="events",
                    help="events: EventsExecutor (our nodes'); single: SingleThreadedExecutor")
    args = ap.parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    try:
        if args.role == "pong":
            return _pong(args.executor)
        return _ping(args.seconds, args.out, executor=args.executor)
    finally:
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
