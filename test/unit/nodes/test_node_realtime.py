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
import re
import subprocess
import sys

import pytest

from adbsmc_ros.core.params import ParameterError, Schema
from adbsmc_ros.ros.rt import CPU_AFFINITY, RT_PARAMS, RT_PRIORITY, apply_realtime_params
from helpers.constants import START_TIMEOUT

WARNING = "realtime settings ignored"  # the start of apply_realtime's one warning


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


MODULES = {"mujoco_bridge": "sim_bridge.mujoco_bridge", "fci_bridge": "adbsmc_ros.hardware.fci_bridge",
           "adbsmc_controller": "adbsmc_ros.nodes.controller_node",
           "disturbance_injector": "adbsmc_ros.nodes.injector_node", "bag_recorder": "adbsmc_ros.nodes.recorder_node"}


def _start_params(node: str, tmp_path) -> dict:
    """What each node needs to get past its own start-up checks (and not talk to the others)."""
    return {"mujoco_bridge": {"command_topic": "/rt_test/commands"},  # no controller matches: it waits
            "fci_bridge": {"robot_ip": "127.0.0.2"},  # nothing listens there (franka-sim binds 127.0.0.1)
            "adbsmc_controller": {}, "disturbance_injector": {},
            "bag_recorder": {"path": str(tmp_path / "bag")}}[node]


# -- declared: the same pair, with descriptors, read_only --------------------------------------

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


# -- the helper, in-process (the scheduler calls monkeypatched: nothing really changes) ---------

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


# -- the real nodes ------------------------------------------------------------------------------

#: run "python -c NO_RT -m module ..." : RLIMIT_RTPRIO 0 and CAP_SYS_NICE out of the bounding set
#: (PR_CAPBSET_DROP = 24, CAP_SYS_NICE = 23; fails harmlessly without CAP_SETPCAP, i.e. not root, where
#: there is no CAP_SYS_NICE to drop), then exec: the kernel refuses SCHED_FIFO to the node
NO_RT = ("import ctypes, os, resource, sys; resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0)); "
         "ctypes.CDLL(None, use_errno=True).prctl(24, 23, 0, 0, 0); "
         "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])")
PROBE = ("import os\n"
         "try:\n"
         "    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))\n"
         "    print('permitted')\n"
         "except PermissionError:\n"
         "    print('refused')\n")


@pytest.mark.graph
def test_bad_cpu_affinity_stops_every_node_with_exit_2_naming_it(tmp_path):
    from adbsmc_ros.graph.supervisor import Graph, ros_param_args

    procs = []
    with Graph(log_dir=str(tmp_path / "logs")) as g:  # only for its private-domain environment
        for node, module in MODULES.items():
            args = ros_param_args({**_start_params(node, tmp_path), "cpu_affinity": "3-1"})
            procs.append((node, subprocess.Popen([g.python, "-m", module, *args], env=g.env, stdout=subprocess.PIPE,
                                                 stderr=subprocess.PIPE, text=True)))
        for node, p in procs:
            _, err = p.communicate(timeout=START_TIMEOUT)
            assert p.returncode == 2, (node, p.returncode, err[-1500:])
            assert "invalid parameter: parameter 'cpu_affinity' = '3-1'" in err, (node, err[-1500:])
    assert not (tmp_path / "bag").exists()  # the recorder stopped before creating its bag


def _threads(pid: int) -> list[int]:
    return [int(t) for t in os.listdir(f"/proc/{pid}/task")]


@pytest.mark.graph
def test_refused_priority_is_one_warning_and_every_node_goes_on(tmp_path):
    """Each node started with rt_priority 10 where the kernel refuses SCHED_FIFO and cpu_affinity one
    allowed CPU: exactly one warning (the priority, not the affinity), the node goes on to its 'ready'
    (fci_bridge: to connecting to the robot, which is not there: exit 2 naming robot_ip), and every
    thread of the running node — the middleware's included — is on that CPU and not SCHED_FIFO."""
    from adbsmc_ros.graph.supervisor import Graph, ros_param_args

    probe = subprocess.run([sys.executable, "-c", NO_RT, "-c", PROBE], capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip() == "refused", ("the kernel must refuse SCHED_FIFO in the test's node processes",
                                               probe.stdout, probe.stderr)
    cpu = max(os.sched_getaffinity(0))
    ready = {"mujoco_bridge": r"ready: timing=", "adbsmc_controller": r"ready: controller=",
             "disturbance_injector": r"ready: scenario", "bag_recorder": r"ready: recording",
             "fci_bridge": r"connecting to 127\.0\.0\.2"}
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        for node, module in MODULES.items():
            args = ros_param_args({**_start_params(node, tmp_path), "rt_priority": 10, "cpu_affinity": str(cpu)})
            g.start(node, [g.python, "-c", NO_RT, "-m", module, *args], expect_exit=node == "fci_bridge")
        g.forget_failure("fci_bridge")  # its exit 2 (no robot) is expected, not a failure of the graph
        for node in MODULES:
            g.wait_for_output(node, ready[node], timeout=START_TIMEOUT)
            if node == "fci_bridge":
                continue
            pid = g.nodes[node].pid
            tids = _threads(pid)
            assert len(tids) > 1, (node, "the middleware's threads exist by the time the node is ready")
            for tid in tids:
                try:
                    assert os.sched_getaffinity(tid) == {cpu}, (node, tid)
                    assert os.sched_getscheduler(tid) != os.SCHED_FIFO, (node, tid)
                except ProcessLookupError:  # a thread that ended meanwhile
                    pass
        assert g.wait("fci_bridge", timeout=START_TIMEOUT) == 2
        for node in MODULES:
            if node != "fci_bridge":
                g.stop(node)
    for node in MODULES:
        out = g.nodes[node].output()
        warnings = [line for line in out.splitlines() if WARNING in line]
        assert len(warnings) == 1, (node, warnings, out[-2000:])
        w = warnings[0]
        assert "WARN" in w and "SCHED_FIFO priority 10 not applied" in w and "Operation not permitted" in w, (node, w)
        assert "CPU affinity" not in w, (node, w)  # the affinity was permitted and applied
        assert re.search(ready[node], out[out.index(w):]), (node, "the node went on after the warning")
    assert "invalid parameter: parameter 'robot_ip' = '127.0.0.2': cannot connect" in g.nodes["fci_bridge"].output()
