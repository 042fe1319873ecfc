"""Every node's realtime parameters (``rt_priority``, ``cpu_affinity``; adbsmc_ros/ros/rt.py).

For mujoco_bridge, fci_bridge, adbsmc_controller, disturbance_injector and bag_recorder: the same two
parameters (one shared pair of Param objects), declared with a descriptor and read_only (applied once at
start-up); a malformed ``cpu_affinity`` stops the node with exit 2 naming it; a priority the OS refuses is
exactly ONE warning and the node goes on.

No test leaves a process at SCHED_FIFO (we may run as root, where it is permitted, on a shared machine):
the in-process tests monkeypatch the scheduler calls; the node processes run with CAP_SYS_NICE dropped
from their bounding set and RLIMIT_RTPRIO 0, so the kernel itself refuses SCHED_FIFO (EPERM) —
checked on a throwaway child first.
"""
from __future__ import annotations

import os

import pytest

from adbsmc_ros.core.params import ParameterError, Schema
from adbsmc_ros.ros.rt import CPU_AFFINITY, RT_PARAMS, RT_PRIORITY, apply_realtime_params


def _schemas():
    """node name → (its declared schema, its runtime-settable names, joint count for declare_schema)."""
    from adbsmc_ros.nodes import controller_node, injector_node, recorder_node
    from sim_bridge import mujoco_bridge as bridge_node
    from adbsmc_ros.hardware import fci_bridge

    return {
        "mujoco_bridge": (bridge_node.bridge_schema(), bridge_node.DYNAMIC, 7),
        "fci_bridge": (fci_bridge.FCI_BRIDGE_SCHEMA, (), fci_bridge.N),
        "adbsmc_controller": (controller_node.CONTROLLER_NODE_SCHEMA, controller_node.DYNAMIC, 7),
        "disturbance_injector": (injector_node.INJECTOR_SCHEMA, injector_node.DYNAMIC, 7),
        "bag_recorder": (recorder_node.RECORDER_SCHEMA, (), None),
    }


from helpers.constants import NODE_MODULES as MODULES  # noqa: E402


def test_every_node_declares_the_shared_pair_read_only_with_descriptors(monkeypatch):
    """Each node's schema holds the very Param objects of rt.py (declared once), none is settable at
    runtime, and declare_schema — the call every node makes — declares them on a real rclpy node with
    a descriptor (description, integer range) and read_only, which rclpy then enforces."""
    import rclpy
    from rcl_interfaces.msg import ParameterType
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from adbsmc_ros.ros.params import declare_schema

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")  # a participant that talks to nobody
    schemas = _schemas()
    assert set(schemas) == set(MODULES)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        for name, (schema, dynamic, n) in schemas.items():
            assert schema[RT_PRIORITY.name] is RT_PRIORITY and schema[CPU_AFFINITY.name] is CPU_AFFINITY, name
            assert not {p.name for p in RT_PARAMS} & set(dynamic), name
            node = rclpy.create_node(f"rt_{name}", context=ctx)
            try:
                p, _ = declare_schema(node, schema, n_joints=n, dynamic=dynamic)
                assert (p.rt_priority, p.cpu_affinity) == (0, ""), name  # off by default
                prio, cpus = node.describe_parameters([RT_PRIORITY.name, CPU_AFFINITY.name])
                assert prio.read_only and cpus.read_only, name
                assert prio.type == ParameterType.PARAMETER_INTEGER and cpus.type == ParameterType.PARAMETER_STRING
                assert (prio.integer_range[0].from_value, prio.integer_range[0].to_value) == (0, 99), name
                assert "SCHED_FIFO" in prio.description and "taskset" in cpus.description, name
                r = node.set_parameters([Parameter(RT_PRIORITY.name, value=80)])[0]
                assert not r.successful and "read-only" in r.reason, (name, r.reason)
            finally:
                node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    # one schema of each node as the docs list it: the pair appears in every node's table
    from helpers.tools import load_tool

    docs = load_tool("parameter_docs")
    NODES, node_table = docs.NODES, docs.node_table

    for name in NODES:
        table = node_table(name)
        assert "| `rt_priority` | int | `0` | [0, 99] | read-only |" in table, name
        assert "| `cpu_affinity` | str | `''` | any string | read-only |" in table, name


class Log:
    def __init__(self):
        self.warnings = []

    def warning(self, msg):
        self.warnings.append(msg)


def _refuse(*args):
    raise PermissionError(1, "Operation not permitted")


def test_refused_priority_is_one_warning_and_goes_on(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", _refuse)
    log = Log()
    out = apply_realtime_params({"rt_priority": 80, "cpu_affinity": ""}, log)
    assert len(log.warnings) == 1 and out["warning"] == log.warnings[0]
    assert "SCHED_FIFO priority 80 not applied" in log.warnings[0] and "Operation not permitted" in log.warnings[0]
    assert out["priority"] == 0  # what holds afterwards: not SCHED_FIFO


def test_both_refused_is_still_one_warning(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", _refuse)
    monkeypatch.setattr(os, "sched_setaffinity", _refuse)
    log = Log()
    allowed = sorted(os.sched_getaffinity(0))
    out = apply_realtime_params({"rt_priority": 50, "cpu_affinity": str(allowed[0])}, log)
    assert len(log.warnings) == 1
    assert "SCHED_FIFO" in log.warnings[0] and "CPU affinity" in log.warnings[0]
    assert out["cpus"] == allowed  # unchanged


def test_off_calls_nothing(monkeypatch):
    def boom(*args):
        raise AssertionError("the scheduler must not be touched with rt_priority 0 and cpu_affinity ''")

    monkeypatch.setattr(os, "sched_setscheduler", boom)
    monkeypatch.setattr(os, "sched_setaffinity", boom)
    log = Log()
    out = apply_realtime_params({"rt_priority": 0, "cpu_affinity": ""}, log)
    assert log.warnings == [] and out["warning"] is None


@pytest.mark.parametrize("values, name", [
    ({"rt_priority": 0, "cpu_affinity": "3-1"}, "cpu_affinity"),
    ({"rt_priority": 0, "cpu_affinity": "two"}, "cpu_affinity"),
    ({"rt_priority": 0, "cpu_affinity": "-1"}, "cpu_affinity"),
    ({"rt_priority": 100, "cpu_affinity": ""}, "rt_priority"),
])
def test_malformed_values_are_parameter_errors_naming_the_parameter(monkeypatch, values, name):
    monkeypatch.setattr(os, "sched_setscheduler", _refuse)  # never reached; never a real change
    with pytest.raises(ParameterError, match=f"parameter '{name}'"):
        apply_realtime_params(values, Log())


def test_the_schema_rejects_a_priority_out_of_range_first():
    with pytest.raises(ParameterError, match="'rt_priority' = 100 is out of range"):
        Schema("x", RT_PARAMS).resolve({"rt_priority": 100})
