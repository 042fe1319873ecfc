"""The message path in bytes, in real node processes (adbsmc_ros/ros/cdr.py, docs/ros_graph.md).

* two adbsmc_controller processes get the same states — one in the bridge's layout (read in place),
  the other from "another publisher": joints reversed, an extra finger joint, a frame_id (decoded by
  rclpy, then read at the learned layout) — and answer every state with bit-identical commands, equal
  to those of a ControlLoop in this process fed the same states as plain arrays (no CDR anywhere);
* in the graph of ``adbsmc run`` /clock has one reader per tick: the recorder's own (the controller
  and the injector take their time from the states' stamps; the recorder's TimeSource is off).
"""
from __future__ import annotations

import re
import time

import numpy as np

from adbsmc_ros.graph.supervisor import Graph
from adbsmc_ros.core.models import PANDA_ARM_JOINTS
from helpers import msgs


CONTROLLER = "adbsmc_ros.nodes.controller_node"
PANDA = list(PANDA_ARM_JOINTS)
HOME = [0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397]
K = 60  # states fed to both controllers
DISCOVERY_TIMEOUT = 120.0  # s: a bound on waiting for discovery on a loaded 2-core machine, never a window


def _state(names, frame_id, k, q, dq):
    return msgs.joint_state(names, k * 1_000_000, q, dq, [0.0] * len(names), frame_id=frame_id)


def test_another_publishers_layout_is_decoded_and_gives_the_same_commands(tmp_path, monkeypatch):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from sensor_msgs.msg import JointState

    params = {"max_state_age": 0.0, "watchdog_timeout": 0.0, "state_reliability": "reliable", "command_depth": 1000}
    got = {"a": {}, "b": {}}
    with Graph(log_dir=tmp_path / "logs") as g:
        for key in ("a", "b"):
            g.start_node(key, CONTROLLER, expect_exit=False, remap={"__node": f"controller_{key}"},
                         params={**params, "state_topic": f"/{key}/joint_states", "command_topic": f"/{key}/commands"})
        for key in ("a", "b"):
            g.wait_for_output(key, "ready", timeout=90)
        rel = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        with g.participant("states") as (node, ex):
            pubs = {key: node.create_publisher(JointState, f"/{key}/joint_states", rel) for key in ("a", "b")}
            for key in ("a", "b"):
                node.create_subscription(Float64MultiArray, f"/{key}/commands",
                                         lambda m, key=key: got[key].setdefault(int(m.layout.data_offset),
                                                                                np.array(m.data)), rel)

            def spin_until(cond, what, timeout=60.0):
                deadline = time.monotonic() + timeout
                while not cond():
                    assert time.monotonic() < deadline, what
                    ex.spin_once(timeout_sec=0.01)

            rng = np.random.default_rng(7)
            sent = []
            for k in range(K):
                q = np.array(HOME) + 0.01 * rng.standard_normal(7)
                dq = 0.05 * rng.standard_normal(7)
                sent.append((q, dq))
                a = _state(PANDA, "", k, q, dq)  # the bridge's layout
                b = _state(PANDA[::-1] + ["panda_finger_joint1"], "panda_link0", k,
                           list(q[::-1]) + [0.04], list(dq[::-1]) + [0.0])
                if k == 0:  # discovery: state 0 again until both answered
                    deadline = time.monotonic() + 60.0
                    while not (0 in got["a"] and 0 in got["b"]):
                        assert time.monotonic() < deadline, "state 0 never answered by both"
                        pubs["a"].publish(a)
                        pubs["b"].publish(b)
                        end = time.monotonic() + 0.1
                        while time.monotonic() < end:
                            ex.spin_once(timeout_sec=0.01)
                    continue
                pubs["a"].publish(a)
                pubs["b"].publish(b)
                spin_until(lambda k=k: k in got["a"] and k in got["b"], f"state {k} not answered by both")
        for key in ("a", "b"):
            g.stop(key)
        out = {key: g.nodes[key].output() for key in ("a", "b")}
    assert sorted(got["a"]) == sorted(got["b"]) == list(range(K))
    for k in range(K):
        assert got["a"][k].tobytes() == got["b"][k].tobytes(), f"state {k}: {got['a'][k]} vs {got['b'][k]}"
    assert np.abs(np.array([got["a"][k] for k in range(K)])).max() > 0.0  # the law answered, not only zeros
    # the node's cycle without any message: what the node builds from the same (default) setup
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.control_loop import ControlLoop

    setup = load_panda_setup(None)
    loop = ControlLoop(setup.make_controller("adbsmc", setup.model), setup.reference, PANDA, setup.control_dt,
                       900.0, 0.0, setup.robot.tau_max)
    for k in range(K):
        tau = loop.answer(PANDA, k * 1_000_000, sent[k][0], sent[k][1])[0]
        assert tau.tobytes() == got["a"][k].tobytes(), f"state {k}: node {got['a'][k]} vs in-process {tau}"
    counts = {key: re.search(r"states read in place (\d+), decoded (\d+), undecodable (\d+)", out[key]).groups()
              for key in out}
    fast_a, dec_a, _ = map(int, counts["a"])
    fast_b, dec_b, _ = map(int, counts["b"])
    assert dec_a == 0 and fast_a >= K, counts  # the bridge's layout: never decoded
    assert dec_b == 1 and fast_b >= K - 1, counts  # another layout: decoded once, then learned


def test_clock_has_one_reader_in_the_run_graph(tmp_path):
    """The nodes of ``adbsmc run`` but the bridge, as its description starts them: /clock is read by
    the recorder alone, once (its reliable subscription)."""
    from rclpy.qos import ReliabilityPolicy

    from adbsmc_ros.graph.description import sim_graph

    specs = {s.key: s for s in sim_graph("adbsmc", "impact", 1.0, "lockstep", 0.001, HOME, PANDA,
                                         str(tmp_path / "bag"))}
    with Graph(log_dir=tmp_path / "logs") as g:
        for key in ("recorder", "injector", "controller"):
            s = specs[key]
            g.start_node(key, s.module, params=s.parameters, expect_exit=False)
        for key in ("recorder", "injector", "controller"):
            g.wait_for_output(key, "ready", timeout=90)
        with g.participant("probe") as (node, ex):
            # discovery, waited for as an event: every node's reader of /joint_states known (a node's TimeSource
            # subscribes /clock before the node's own subscriptions, and a participant announces its readers in
            # order: so any /clock reader of theirs is known too), and the recorder's main node's TimeSource
            # reader gone (it switches sim time off once its own /clock subscription exists). An extra reader
            # that stays fails the wait, naming the readers.
            def clock_readers():
                return [(r.node_name, r.qos_profile.reliability) for r in node.get_subscriptions_info_by_topic("/clock")]

            expected = [("bag_recorder_take", ReliabilityPolicy.RELIABLE)]  # the recorder's subscriptions node
            deadline = time.monotonic() + DISCOVERY_TIMEOUT
            while not (node.count_subscribers("/joint_states") == 3 and clock_readers() == expected):
                assert time.monotonic() < deadline, (
                    f"waited {DISCOVERY_TIMEOUT:.0f} s for 3 readers of /joint_states (recorder, injector, controller; "
                    f"have {node.count_subscribers('/joint_states')}) and {expected} alone on /clock: {clock_readers()}")
                g.check()
                ex.spin_once(timeout_sec=0.05)
