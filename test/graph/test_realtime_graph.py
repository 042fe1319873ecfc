"""Every reader of the realtime bridge's states matches it (issue 16 made the realtime loop publish best effort).

A reliable reader does not match a best-effort writer: the realtime bridge (adbsmc_ros/ros/qos.py) must be
read best effort by every node of the realtime graph. Found after the merges: the injector subscribed
reliable, answered no state, and no disturbance was injected in a realtime run (``adbsmc bench`` showed its
CPU at 1 µs per step). Real processes (Graph, private domain): a realtime ``mujoco_bridge`` running until
stopped and the injector with exactly the parameters ``adbsmc run`` gives it in realtime; the test listens
to the injector's disturbance topic and waits — bounded generously, a bound and not a timing — for its
first answer to a state of the bridge.
"""
from __future__ import annotations

import time

import pytest

from adbsmc_ros.graph.supervisor import Graph
from adbsmc_ros.graph.description import sim_graph
from helpers.constants import START_TIMEOUT
from adbsmc_ros.core.models import PANDA_ARM_JOINTS

pytestmark = [pytest.mark.graph]



def test_the_injector_answers_the_realtime_bridges_states(tmp_path):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    specs = {s.key: s for s in sim_graph("adbsmc", "random", 8.0, "realtime", 0.001, [0.0] * 7,
                                         list(PANDA_ARM_JOINTS), str(tmp_path / "bag"))}
    inj = dict(specs["injector"].parameters, wait_for_subscribers=0)  # no recorder/controller in this graph
    assert inj["state_reliability"] == "best_effort"
    got = []
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", params={"timing": "realtime", "duration": 0.0},
                     expect_exit=False)
        g.start_node("injector", "adbsmc_ros.nodes.injector_node", params=inj, expect_exit=False)
        with g.participant("listener") as (node, ex):
            qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
            node.create_subscription(Float64MultiArray, "/mujoco_bridge/disturbance_torque", got.append, qos)
            deadline = time.monotonic() + START_TIMEOUT
            while not got and time.monotonic() < deadline:
                g.check()  # a node that died is a failure, not a timeout
                ex.spin_once(timeout_sec=0.1)
        g.stop("injector")
        tail = g.nodes["injector"].tail()
    assert got, f"the injector answered no state of the realtime bridge within {START_TIMEOUT} s:\n{tail}"
    assert len(got[0].data) == 7
