"""The fci_bridge graph tests' shared parts: the graph inside franka-sim's network namespace and the loop's nodes
started at the loop's CPU priority (test/graph/test_fci_bridge_graph.py, test_fci_bridge_replay.py)."""
from __future__ import annotations

import os
import sys

from adbsmc_ros.graph.franka_sim_peer import nice_prefix
from adbsmc_ros.graph.supervisor import Graph, ros_param_args
from helpers.constants import LOOP_NICENESS, PEER_REAL_TIME_FACTOR

DT = 0.001  # s: the robot's cycle

#: s of robot time without a command before fci_bridge ramps the torque to 0, in the runs that must track:
#: long enough that no load stall of the controller ever reaches it (2 s robot time = 8 s of wall time at
#: the peer's real-time factor); the ramp itself is tested with 0.05 s where the controller is killed
COMMAND_TIMEOUT = 2.0


def controller_params(**extra):
    return {"config": "fr3", "use_sim_time": True, "controller": "adbsmc", **extra}


def peer_graph(tmp_path, peer, tag):
    return Graph(log_dir=tmp_path / tag / "logs", argv_prefix=peer.netns_prefix)


def start_loop_node(g, name, module, params, **kw):
    """A node of the 1 kHz loop (bridge, controller), with the loop's CPU priority (LOOP_NICENESS)."""
    argv = [*nice_prefix(LOOP_NICENESS), sys.executable, "-m", module, *ros_param_args(params)]
    return g.start(name, argv, **kw)


def start_bridge(g, tmp, name="bridge", **params):
    rtf = PEER_REAL_TIME_FACTOR
    # wait for the answer to each state up to 3/4 of the (slowed) cycle, as FCI leaves a client its cycle
    p = {"robot_ip": "127.0.0.1", "summary_path": os.fspath(tmp / f"{name}.json"),
         "command_wait": 0.75 * DT / rtf, **params}
    start_loop_node(g, name, "adbsmc_ros.hardware.fci_bridge", p)
    g.wait_for_output(name, "ready: torque control", timeout=60)


def start_controller(g, name="controller", **extra):
    start_loop_node(g, name, "adbsmc_ros.nodes.controller_node", controller_params(**extra), expect_exit=False)
