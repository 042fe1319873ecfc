"""Node parameters as a ROS 2 user meets them: every parameter declared with a descriptor (range,
unit, read_only), runtime changes validated by a set-callback, one graph-wide parameter file.

Real nodes in subprocesses (Graph: private domain, localhost-only); the test talks to them through
rclpy's parameter services (rcl_interfaces ListParameters / DescribeParameters / SetParameters /
GetParameters), which is what ``ros2 param list|describe|set|get`` call.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import time


from adbsmc_ros.graph.supervisor import Graph
from helpers.paths import REPO

ROOT = REPO
GRAPH_YAML = os.path.join(ROOT, "config", "graph.yaml")
SERVICE_TIMEOUT = 30.0  # s: discovery of a fresh node on a loaded 2-core machine


@contextlib.contextmanager
def param_client(g, monkeypatch):
    """An in-process rclpy participant on the graph's domain; yields call(node, srv, request)."""
    from rcl_interfaces import srv

    with g.participant("param_client") as (node, ex):
        clients = {}

        def call(target, kind, request):
            key = (target, kind)
            if key not in clients:
                typ = {"list_parameters": srv.ListParameters, "describe_parameters": srv.DescribeParameters,
                       "set_parameters": srv.SetParameters, "get_parameters": srv.GetParameters}[kind]
                clients[key] = node.create_client(typ, f"/{target}/{kind}")
            cli = clients[key]
            deadline = time.monotonic() + SERVICE_TIMEOUT
            while not cli.service_is_ready():
                assert time.monotonic() < deadline, f"/{target}/{kind} never appeared"
                g.check()
                ex.spin_once(timeout_sec=0.05)
            fut = cli.call_async(request)
            while not fut.done():
                assert time.monotonic() < deadline, f"/{target}/{kind} never answered"
                ex.spin_once(timeout_sec=0.05)
            return fut.result()

        yield call


def _value(v):
    from rclpy.parameter import Parameter

    return Parameter.from_parameter_msg(type("P", (), {"name": "x", "value": v})()).value


def _set(call, node, name, value):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return call(node, "set_parameters", req).results[0]


def _get(call, node, name):
    from rcl_interfaces.srv import GetParameters

    return _value(call(node, "get_parameters", GetParameters.Request(names=[name])).values[0])


def test_controller_parameters_declared_validated_and_applied(tmp_path, monkeypatch):
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, ListParameters

    from adbsmc_ros.core.controllers import ADBSMC_SCHEMA, CONTROLLERS

    with Graph(log_dir=str(tmp_path)) as g:
        g.start_node("controller", "adbsmc_ros.nodes.controller_node", params={"use_sim_time": True},
                     expect_exit=False)
        with param_client(g, monkeypatch) as call:
            names = set(call("adbsmc_controller", "list_parameters", ListParameters.Request()).result.names)
            # every gain that shapes the law is listed, for every controller of the setup
            assert {f"adbsmc.{p.name}" for p in ADBSMC_SCHEMA.params} <= names
            for c in CONTROLLERS:
                assert any(n.startswith(c + ".") for n in names), c
            assert {"reference.q0", "observer_bandwidth", "smooth_start_rate", "tau_max"} <= names
            d = call("adbsmc_controller", "describe_parameters",
                     DescribeParameters.Request(names=["smooth_start_rate", "adbsmc.alpha", "wait_for_subscribers"])
                     ).descriptors
            rate, alpha, wait = d
            assert rate.type == ParameterType.PARAMETER_DOUBLE and not rate.read_only
            assert (rate.floating_point_range[0].from_value, rate.floating_point_range[0].to_value) == (0.0, 1000.0)
            assert "N·m/s" in rate.description
            assert alpha.read_only and alpha.type == ParameterType.PARAMETER_DOUBLE_ARRAY and "per joint" in \
                alpha.additional_constraints
            assert wait.integer_range[0].from_value == 0 and wait.integer_range[0].to_value == 100

            # ros2 param set: out of range, open bound, wrong type, read_only → rejected with the reason
            r = _set(call, "adbsmc_controller", "smooth_start_rate", 5000.0)
            assert not r.successful and "out of range" in r.reason
            r = _set(call, "adbsmc_controller", "smooth_start_rate", 0.0)  # (0, 1000]: the open bound
            assert not r.successful and "smooth_start_rate" in r.reason and "(0.0, 1000.0]" in r.reason
            r = _set(call, "adbsmc_controller", "smooth_start_rate", "abc")
            assert not r.successful and "type" in r.reason
            r = _set(call, "adbsmc_controller", "adbsmc.alpha", [1.0] * 7)
            assert not r.successful and "read-only" in r.reason
            r = _set(call, "adbsmc_controller", "tau_max", [87.0] * 6)
            assert not r.successful and "7 values" in r.reason
            # tau_max above the robot's rated torque per joint (Panda: 87 / 12 N·m; issue 16): refused with the bound,
            # also on one wrist joint only; at the rating and below it: taken
            r = _set(call, "adbsmc_controller", "tau_max", [500.0] * 7)
            assert not r.successful and "'tau_max'" in r.reason and "rated torque of the robot 'panda'" in r.reason
            assert "panda_joint1 500 N·m" in r.reason and "87.0" in r.reason, r.reason
            r = _set(call, "adbsmc_controller", "tau_max", [87.0] * 4 + [12.0, 12.0, 12.5])
            assert not r.successful and "panda_joint7 12.5 N·m" in r.reason and "panda_joint1" not in r.reason, r.reason
            assert list(_get(call, "adbsmc_controller", "tau_max")) == [87.0] * 4 + [12.0] * 3  # nothing changed
            r = _set(call, "adbsmc_controller", "tau_max", [50.0] * 4 + [10.0] * 3)
            assert r.successful, r.reason
            assert list(_get(call, "adbsmc_controller", "tau_max")) == [50.0] * 4 + [10.0] * 3
            r = _set(call, "adbsmc_controller", "tau_max", [87.0] * 4 + [12.0] * 3)
            assert r.successful, r.reason  # exactly the rating
            r = _set(call, "adbsmc_controller", "max_state_age", 5.0)  # at most 1 s (a range ROS expresses)
            assert not r.successful and "out of range" in r.reason
            assert _get(call, "adbsmc_controller", "smooth_start_rate") == 900.0
            # a valid change is taken
            r = _set(call, "adbsmc_controller", "smooth_start_rate", 500.0)
            assert r.successful, r.reason
            assert _get(call, "adbsmc_controller", "smooth_start_rate") == 500.0
        g.stop("controller")
    log = open(g.nodes["controller"].log_path, encoding="utf-8").read()
    assert "parameters changed: smooth_start_rate=500.0" in log


def test_one_graph_file_for_every_node(tmp_path, monkeypatch):
    """config/graph.yaml to bridge, controller and injector: each takes its section and the shared
    keys it knows, ignores the rest, and the lockstep loop runs to the end."""
    import yaml

    doc = yaml.safe_load(open(GRAPH_YAML, encoding="utf-8"))
    with Graph(log_dir=str(tmp_path)) as g:
        common = {"params_file": GRAPH_YAML}
        g.start_node("bridge", "sim_bridge.mujoco_bridge", params={"duration": 0.3}, **common)
        g.start_node("injector", "adbsmc_ros.nodes.injector_node", expect_exit=False, **common)
        g.start_node("controller", "adbsmc_ros.nodes.controller_node", expect_exit=False, **common)
        with param_client(g, monkeypatch) as call:
            sec = {k: v["ros__parameters"] for k, v in doc.items()}
            assert list(_get(call, "adbsmc_controller", "adbsmc.beta")) == sec["adbsmc_controller"]["adbsmc"]["beta"]
            assert _get(call, "adbsmc_controller", "max_start_error") == sec["adbsmc_controller"]["max_start_error"]
            assert _get(call, "disturbance_injector", "warn_period") == sec["disturbance_injector"]["warn_period"]
            assert _get(call, "mujoco_bridge", "diagnostics_period") == sec["mujoco_bridge"]["diagnostics_period"]
            assert list(_get(call, "mujoco_bridge", "joint_names")) == sec["/**"]["joint_names"]
        assert g.wait("bridge", timeout=120) == 0
    assert "ignoring shared (/**) parameters" not in open(g.nodes["bridge"].log_path).read()  # it knows both


def test_shared_file_keys_for_other_nodes_are_ignored_own_mistakes_are_errors(tmp_path):
    """config/panda.yaml is all /** (gains, reference): the bridge, injector and recorder start with it
    (today's behaviour was exit 2); an unknown key, a wrong type or an out-of-range value in a node's
    own section stops it with exit 2 and a message naming the parameter."""
    panda = os.path.join(ROOT, "config", "panda.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("mujoco_bridge:\n  ros__parameters:\n    smoth_start_rate: 1.0\n"
                   "disturbance_injector:\n  ros__parameters:\n    control_dt: fast\n"
                   "adbsmc_controller:\n  ros__parameters:\n    smooth_start_rate: 5000.0\n", encoding="utf-8")
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", params_file=panda, expect_exit=False)
        g.start_node("injector", "adbsmc_ros.nodes.injector_node", params_file=panda, expect_exit=False)
        g.start_node("recorder", "adbsmc_ros.nodes.recorder_node", params={"path": str(tmp_path / "bag")},
                     params_file=panda, expect_exit=False)
        for name in ("bridge", "injector", "recorder"):
            g.wait_for_output(name, r"ready", timeout=60)
            assert "ignoring shared (/**) parameters" in g.nodes[name].output()
        assert "adbsmc.alpha" in g.nodes["bridge"].output()
        g.stop("bridge"), g.stop("injector"), g.stop("recorder")
        for name, module, words in (
                ("bad_bridge", "sim_bridge.mujoco_bridge", "unknown parameter(s) 'smoth_start_rate'"),
                ("bad_injector", "adbsmc_ros.nodes.injector_node", "parameter 'control_dt' must be a number"),
                ("bad_controller", "adbsmc_ros.nodes.controller_node", "'smooth_start_rate' = 5000.0 is out of range")):
            proc = subprocess.run([g.python, "-m", module, "--ros-args", "--params-file", str(bad)], env=g.env,
                                  capture_output=True, text=True, timeout=120)
            assert proc.returncode == 2, (name, proc.returncode, proc.stderr[-2000:])
            assert words in proc.stderr, (name, proc.stderr[-2000:])
