"""Every safety bound holds at the robot's limit (issue 16, item 1; the table in docs/safety.md).

The bounds come from the robots' published figures (adbsmc_ros/core/robots.py: libfranka's Panda table,
Franka's FR3 values; FCI.md: 20 lost packets, 1000 N·m/s) and from the sampling theorem. Per-joint bounds
that depend on the robot cannot be a ROS range: the node refuses them at start-up (exit 2, the message
naming the parameter and the bound) and, where the parameter may change at runtime, through
``ros2 param set`` (test/graph/test_node_parameters.py talks to the real parameter services for that).
"""
from __future__ import annotations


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
