"""Every safety bound holds at the robot's limit (issue 16, item 1; the table in docs/safety.md).

The bounds come from the robots' published figures (adbsmc_ros/core/robots.py: libfranka's Panda table,
Franka's FR3 values; FCI.md: 20 lost packets, 1000 N·m/s) and from the sampling theorem. Per-joint bounds
that depend on the robot cannot be a ROS range: the node refuses them at start-up (exit 2, the message
naming the parameter and the bound) and, where the parameter may change at runtime, through
``ros2 param set`` (test/graph/test_node_parameters.py talks to the real parameter services for that).
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.robots import check_per_joint_bound, robot_spec

RATED = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]  # N·m, Panda and FR3 (FCI.md; Franka's FR3 figures)


def test_both_robots_are_rated_87_and_12_newton_metres():
    for robot in ("panda", "fr3"):
        assert list(robot_spec(robot).tau_max) == RATED
        assert robot_spec(robot).tau_rate_max == 1000.0


def test_per_joint_bound_names_the_parameter_the_joint_and_the_bound():
    check_per_joint_bound("tau_max", RATED, RATED, "N·m", "the rating")  # at the bound: allowed
    with pytest.raises(ParameterError) as info:
        check_per_joint_bound("tau_max", [500.0] + RATED[1:], RATED, "N·m", "the rating", [f"j{i}" for i in range(7)])
    msg = str(info.value)
    assert "'tau_max'" in msg and "j0 500 N·m" in msg and "the rating" in msg and "87.0" in msg
    with pytest.raises(ParameterError, match="below"):
        check_per_joint_bound("q_min", [-3.0] * 7, [-2.0] * 7, "rad", "the limit", lower=True)


@pytest.mark.parametrize("robot, params, words", [
    ("panda", {"tau_max": [88.0] + RATED[1:]}, "'tau_max'"),
    ("fr3", {"tau_max": RATED[:6] + [12.5]}, "'tau_max'"),
    ("panda", {"dq_max": [3.0] * 7}, "'dq_max'"),
    ("fr3", {"q_max": [3.0] * 7}, "'q_max'"),
    ("panda", {"q_min": [-3.0] * 7}, "'q_min'"),
    ("panda", {"tau_rate_max": 2000.0}, "'tau_rate_max'"),
    ("panda", {"first_command_tol": 5.0}, "'first_command_tol'"),
    ("panda", {"tau_ext_filter_hz": 600.0}, "'tau_ext_filter_hz'"),
])
def test_the_simulated_robot_is_never_looser_than_the_real_one(robot, params, words):
    from sim_bridge.mujoco_backend import MujocoBackend

    with pytest.raises(ParameterError, match=words):  # (the FR3's limits follow robot:=fr3 unless given)
        MujocoBackend({"robot": robot, **params})


def test_tighter_than_the_robot_is_allowed():
    from sim_bridge.mujoco_backend import MujocoBackend

    b = MujocoBackend({"tau_max": [50.0] * 4 + [10.0] * 3, "tau_rate_max": 500.0, "first_command_tol": 0.5,
                       "dq_max": [1.0] * 7})
    assert b.fci.params.tau_max.tolist() == [50.0] * 4 + [10.0] * 3


def test_ranges_ros_can_express():
    from adbsmc_ros.fci.bridge_loop import LOOP_SCHEMA

    with pytest.raises(ParameterError, match="max_consecutive_misses"):
        LOOP_SCHEMA.resolve({"max_consecutive_misses": 21})  # FCI aborts after 20 lost packets
    LOOP_SCHEMA.resolve({"max_consecutive_misses": 20})


# -- the nodes refuse them at start-up: exit 2, naming the parameter and the bound -------------------

BRIDGE, CONTROLLER, RECORDER = "sim_bridge.mujoco_bridge", "adbsmc_ros.nodes.controller_node", \
    "adbsmc_ros.nodes.recorder_node"
START_CASES = [
    ("controller 500 N·m", CONTROLLER, ["tau_max:=[500.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]"],
     ["'tau_max'", "rated torque of the robot 'panda'", "500"]),
    ("controller fr3 wrist", CONTROLLER, ["config:=fr3", "tau_max:=[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 13.0]"],
     ["'tau_max'", "rated torque of the robot 'fr3'", "fr3_joint7 13 N·m"]),
    ("controller state age", CONTROLLER, ["max_state_age:=5.0"], ["'max_state_age'", "out of range"]),
    ("bridge torque", BRIDGE, ["tau_max:=[100.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]"], ["'tau_max'", "rated torque"]),
    ("bridge fr3 speed", BRIDGE, ["robot:=fr3", "dq_max:=[2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 6.0]"],
     ["'dq_max'", "rated joint speed"]),
    ("bridge misses", BRIDGE, ["max_consecutive_misses:=50"], ["'max_consecutive_misses'", "out of range"]),
    ("recorder flush", RECORDER, ["path:=/tmp/adbsmc_bounds_never_created", "flush_period:=5.0"],
     ["'flush_period'", "out of range"]),
]


@pytest.mark.graph
def test_nodes_refuse_bounds_above_the_robot_at_start_up(tmp_path):
    from adbsmc_ros.graph.supervisor import Graph

    with Graph(log_dir=str(tmp_path / "logs")) as g:  # only for its private-domain environment
        procs = []
        for case, module, params, words in START_CASES:
            argv = [sys.executable, "-m", module, "--ros-args"] + [a for p in params for a in ("-p", p)]
            procs.append((case, words, subprocess.Popen(argv, env=g.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                        text=True)))
            if len(procs) % 4 == 0:  # a few at a time: 2 cores
                for p in procs[-4:]:
                    p[2].wait(timeout=120)
        for case, words, p in procs:
            _, err = p.communicate(timeout=120)
            assert p.returncode == 2, (case, p.returncode, err[-1500:])
            for w in words:
                assert w in err, (case, w, err[-1500:])
