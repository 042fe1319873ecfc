"""One graph description for ``adbsmc run`` and the launch files (launch/launch_ros are not installable here).

What can be tested without ``ros2 launch``: ``adbsmc run`` starts exactly the description's nodes,
parameters and remappings; every parameter named there is declared by that node; the launch files
compile; their translation to launch actions (run against stand-in ``launch``/``launch_ros``
modules that record the calls) passes every node, parameter and remapping through unchanged.
"""
from __future__ import annotations

import ast
import os
import py_compile
import sys
import types

import pytest
import yaml

from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.graph.description import (
    EXECUTABLES,
    HARDWARE_BAG_TOPICS,
    IncludeSpec,
    NodeSpec,
    ProcessSpec,
    hardware_graph,
    sim_graph,
)
from helpers.paths import REPO

ROOT = REPO
LAUNCH = os.path.join(ROOT, "launch")


class _Stop(Exception):
    pass


class _RecordingGraph:
    """Stands in for graph.supervisor.Graph: records start_node calls, never starts a process."""

    started: list = []

    def __init__(self, *a, **k):
        self.log_dir = k.get("log_dir", ".")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def start_node(self, name, module, params=None, params_file=None, remap=None, expect_exit=True, **kw):
        type(self).started.append((name, module, dict(params or {}), dict(remap or {}), expect_exit))
        if name == "controller":
            raise _Stop()

    def wait_for_output(self, *a, **k):
        return ""


def test_adbsmc_run_starts_exactly_the_description(monkeypatch, tmp_path):
    from adbsmc_ros.graph import supervisor as graph_mod
    from adbsmc_ros.graph.run import run_graph
    from adbsmc_ros.core.config import load_panda_setup

    _RecordingGraph.started = []
    monkeypatch.setattr(graph_mod, "Graph", _RecordingGraph)
    out = tmp_path / "run"
    with pytest.raises(_Stop):
        run_graph("smc", "joint_step", 0.5, "lockstep", str(out), log=None)
    setup = load_panda_setup(None)
    specs = sim_graph("smc", "joint_step", 0.5, "lockstep", setup.control_dt, setup.reference(0.0).q_d,
                      setup.joint_names, str(out / "bag"), summary_path=str(out / "bridge.json"))
    expect = [(s.key, s.module, s.parameters, dict(s.remappings), s.expect_exit) for s in specs]
    assert _RecordingGraph.started == expect
    # and the description itself says what adbsmc run is documented to do
    by = {s.key: s for s in specs}
    assert [s.key for s in specs] == ["recorder", "bridge", "injector", "controller"]
    assert by["bridge"].parameters["lockstep_wait_disturbance"] is True
    # lockstep's per-step links best effort (the nodes' defaults; a lost answer is recovered by the bridge's
    # republish), the recorder's reliable
    assert "state_reliability" not in by["controller"].parameters
    assert "command_reliability" not in by["bridge"].parameters
    assert by["bridge"].parameters["disturbance_reliability"] == "best_effort"
    assert by["injector"].parameters["state_reliability"] == "best_effort"
    assert by["injector"].parameters["target"] == "bridge"
    assert by["bridge"].expect_exit and not by["controller"].expect_exit
    # time from the states' stamps: no /clock for the controller and the injector (the recorder logs sim time)
    assert by["controller"].parameters["use_sim_time"] is False and by["injector"].parameters["use_sim_time"] is False
    assert by["controller"].parameters["watchdog_timeout"] == 0.0 and by["controller"].parameters["max_state_age"] == 0.0
    assert by["recorder"].parameters["use_sim_time"] is True


def _schema_names(key: str) -> set[str]:
    if key == "bridge":
        from sim_bridge.mujoco_bridge import bridge_schema

        return set(bridge_schema().names)
    if key == "controller":
        from adbsmc_ros.nodes.controller_node import CONTROLLER_NODE_SCHEMA

        return set(CONTROLLER_NODE_SCHEMA.names)
    if key == "injector":
        from adbsmc_ros.nodes.injector_node import INJECTOR_SCHEMA

        return set(INJECTOR_SCHEMA.names)
    from adbsmc_ros.nodes.recorder_node import RECORDER_SCHEMA

    return set(RECORDER_SCHEMA.names)


@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_every_described_parameter_is_declared_by_its_node(timing):
    specs = sim_graph("adbsmc", "impact", 1.0, timing, 0.001, [0.0] * 7, [f"j{i}" for i in range(7)], "/tmp/x")
    specs += [s for s in hardware_graph(arm_id="fer") if isinstance(s, NodeSpec)]
    for spec in specs:
        unknown = set(spec.parameters) - _schema_names(spec.key) - {"use_sim_time"}
        assert not unknown, f"{spec.key}: {unknown}"
        exe, module, name = EXECUTABLES[spec.key]
        assert (spec.executable, spec.module, spec.name) == (exe, module, name)


def test_executables_are_console_scripts_of_the_package():
    tree = ast.parse(open(os.path.join(ROOT, "setup.py"), encoding="utf-8").read())
    scripts = {s.split("=")[0].strip(): s.split("=")[1].strip()
               for node in ast.walk(tree) if isinstance(node, ast.Constant) and isinstance(node.value, str)
               for s in [node.value] if "=" in s and ":main" in s}
    for exe, module, _name in EXECUTABLES.values():
        assert scripts[exe] == f"{module}:main"


@pytest.mark.parametrize("arm_id", ["fer", "fr3"])
def test_hardware_graph(arm_id):
    specs = hardware_graph("adbsmc", "joint_step", arm_id, "10.0.0.2", "bagdir", share_dir=ROOT)
    by = {s.key: s for s in specs}
    assert isinstance(by["franka"], IncludeSpec) and by["franka"].package == "franka_bringup"
    assert by["franka"].arguments["robot_ip"] == "10.0.0.2" and by["franka"].arguments["arm_id"] == arm_id
    names = [f"{arm_id}_joint{i}" for i in range(1, 8)]
    for key in ("controller", "injector"):
        assert by[key].parameters["joint_names"] == names and by[key].parameters["use_sim_time"] is False
        assert dict(by[key].remappings) == {"/joint_states": "/franka/joint_states"}
    assert by["controller"].parameters["robot_adds_gravity"] is True
    assert by["injector"].parameters["target"] == "controller"
    spawn = by["effort_controller"]
    assert isinstance(spawn, ProcessSpec) and "effort_controller" in spawn.cmd
    yaml_path = spawn.cmd[spawn.cmd.index("--param-file") + 1]
    doc = yaml.safe_load(open(yaml_path, encoding="utf-8"))
    assert doc["effort_controller"]["ros__parameters"] == {"joints": names, "interface_name": "effort"}
    bag = by["bag"].cmd
    assert bag[:3] == ("ros2", "bag", "record") and set(HARDWARE_BAG_TOPICS) <= set(bag)
    with pytest.raises(ParameterError, match="arm_id"):
        hardware_graph(arm_id="ur5")


def test_bad_arguments_are_parameter_errors():
    with pytest.raises(ParameterError, match="timing"):
        sim_graph("adbsmc", "impact", 1.0, "fast", 0.001, [0.0] * 7, ["a"] * 7, "/tmp/x")
    with pytest.raises(ParameterError, match="duration"):
        sim_graph("adbsmc", "impact", 0.0, "lockstep", 0.001, [0.0] * 7, ["a"] * 7, "/tmp/x")


@pytest.mark.parametrize("name", ["sim.launch.py", "hardware.launch.py", "_description.py"])
def test_launch_files_compile(name, tmp_path):
    py_compile.compile(os.path.join(LAUNCH, name), cfile=str(tmp_path / (name + "c")), doraise=True)


def test_launch_files_are_installed_to_share():
    text = open(os.path.join(ROOT, "setup.py"), encoding="utf-8").read()
    assert '("share/" + package_name + "/launch", glob("launch/*.py"))' in text


def _fake_launch(monkeypatch, share_dir):
    """Stand-in launch / launch_ros modules recording what the launch file builds."""
    made = []

    def recorder(kind):
        def make(*args, **kwargs):
            made.append((kind, args, kwargs))
            return (kind, args, kwargs)
        return make

    mods = {
        "launch": types.ModuleType("launch"),
        "launch.actions": types.ModuleType("launch.actions"),
        "launch.launch_description_sources": types.ModuleType("launch.launch_description_sources"),
        "launch_ros": types.ModuleType("launch_ros"),
        "launch_ros.actions": types.ModuleType("launch_ros.actions"),
    }
    mods["launch"].LaunchDescription = recorder("LaunchDescription")
    for n in ("DeclareLaunchArgument", "OpaqueFunction", "ExecuteProcess", "IncludeLaunchDescription"):
        setattr(mods["launch.actions"], n, recorder(n))
    mods["launch.launch_description_sources"].PythonLaunchDescriptionSource = recorder("Source")
    mods["launch_ros.actions"].Node = recorder("Node")
    for k, m in mods.items():
        monkeypatch.setitem(sys.modules, k, m)
    import ament_index_python.packages as aip

    monkeypatch.setattr(aip, "get_package_share_directory", lambda pkg: share_dir)
    return made


def _load(name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name.replace(".", "_"), os.path.join(LAUNCH, name))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class _Ctx:
    def __init__(self, values):
        self.launch_configurations = values


def test_sim_launch_builds_the_description_nodes(monkeypatch, tmp_path):
    made = _fake_launch(monkeypatch, ROOT)
    mod = _load("sim.launch.py")
    mod.generate_launch_description()
    args = {kw.get("default_value") for kind, a, kw in made if kind == "DeclareLaunchArgument"}
    assert {"adbsmc", "impact", "lockstep"} <= args
    out = str(tmp_path / "o")
    actions = mod._launch_setup(_Ctx({"controller": "smc", "scenario": "random", "timing": "lockstep",
                                      "duration": "2.0", "out": out, "config": ""}))
    specs = mod._specs("smc", "random", "lockstep", "2.0", out, "")
    assert [a[2] for a in actions] == [s.launch_kwargs() for s in specs]
    assert all(a[0] == "Node" for a in actions) and len(actions) == 4


def test_hardware_launch_builds_include_spawner_nodes_and_bag(monkeypatch):
    made = _fake_launch(monkeypatch, ROOT)
    mod = _load("hardware.launch.py")
    mod.generate_launch_description()
    actions = mod._launch_setup(_Ctx({"arm_id": "fer", "robot_ip": "10.1.2.3", "controller": "adbsmc",
                                      "scenario": "joint_step", "bag": "b", "config": ""}))
    kinds = [a[0] for a in actions]
    assert kinds == ["IncludeLaunchDescription", "ExecuteProcess", "Node", "Node", "ExecuteProcess"]
    include = actions[0][2]["launch_arguments"]
    assert ("robot_ip", "10.1.2.3") in include and ("arm_id", "fer") in include
    src = [m for m in made if m[0] == "Source"][0][1][0]
    assert src == os.path.join(ROOT, "launch", "franka.launch.py")
    nodes = [a[2] for a in actions if a[0] == "Node"]
    assert nodes[0]["parameters"][0]["joint_names"][0] == "fer_joint1"
    assert nodes[0]["remappings"] == [("/joint_states", "/franka/joint_states")]


# -- one parameter file for the whole graph: a typo in /** stops adbsmc run and the launch (issue 16, item 6) --

GRAPH_YAML = os.path.join(ROOT, "config", "graph.yaml")


def _sim_specs(params_file=""):
    return sim_graph("adbsmc", "impact", 1.0, "lockstep", 0.001, [0.0] * 7, [f"panda_joint{i}" for i in range(1, 8)],
                     "/tmp/x", params_file=params_file)


def test_the_graph_file_reaches_every_node_and_the_descriptions_parameters_win():
    specs = _sim_specs(GRAPH_YAML)  # config/graph.yaml: every /** key is declared by some node
    for s in specs:
        assert s.params_files == (GRAPH_YAML,)
        assert s.launch_kwargs()["parameters"] == [GRAPH_YAML, s.parameters]  # launch_ros: later entries win
    from adbsmc_ros.graph.supervisor import ros_param_args

    # what adbsmc run passes: the file, then the node's own -p rules, which beat its section of the file
    args = ros_param_args({"duration": 0.3}, GRAPH_YAML, node="mujoco_bridge")
    assert args.index("--params-file") < args.index("-p")
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    ctx = Context()
    rclpy.init(args=["x", *args], context=ctx)
    try:
        node = Node("mujoco_bridge", context=ctx)
        assert node._parameter_overrides["duration"].value == 0.3  # graph.yaml says 8.0 for mujoco_bridge
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("shared, words", [
    ({"contrl_dt": 0.001}, ["'contrl_dt'", "nearest declared: 'control_dt'"]),
    ({"adbsmc": {"alpah": [1.0] * 7}}, ["'adbsmc.alpah'", "nearest declared: 'adbsmc.alpha'"]),
    ({"smoth_start_rate": 500.0, "joint_names": [f"panda_joint{i}" for i in range(1, 8)]},
     ["'smoth_start_rate'", "nearest declared: 'smooth_start_rate'"]),
])
def test_a_shared_key_no_node_declares_stops_the_run_and_the_launch(tmp_path, monkeypatch, shared, words):
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": shared}}), encoding="utf-8")
    with pytest.raises(ParameterError) as info:
        _sim_specs(str(path))
    for w in words:
        assert w in str(info.value), str(info.value)
    assert "joint_names" not in str(info.value)  # a declared shared key is no error
    # adbsmc run stops before it starts anything
    from adbsmc_ros.graph import supervisor as graph_mod
    from adbsmc_ros.graph.run import run_graph

    _RecordingGraph.started = []
    monkeypatch.setattr(graph_mod, "Graph", _RecordingGraph)
    with pytest.raises(ParameterError, match=words[0]):
        run_graph("adbsmc", "impact", 0.5, "lockstep", str(tmp_path / "run"), log=None, params_file=str(path))
    assert _RecordingGraph.started == []
    # and so does the launch file (its description is the same)
    _fake_launch(monkeypatch, ROOT)
    mod = _load("sim.launch.py")
    with pytest.raises(ParameterError, match=words[0]):
        mod._launch_setup(_Ctx({"controller": "adbsmc", "scenario": "impact", "timing": "lockstep", "duration": "1.0",
                                "out": str(tmp_path / "o"), "config": "", "params_file": str(path)}))


def test_a_section_named_after_no_node_is_an_error_too(tmp_path):
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump({"mujoco_brige": {"ros__parameters": {"duration": 1.0}}}), encoding="utf-8")
    with pytest.raises(ParameterError, match="'mujoco_brige' names no node of the graph \\(nearest: 'mujoco_bridge'\\)"):
        _sim_specs(str(path))


def test_the_realtime_bridge_limits_the_rate_as_the_deployed_drivers_do():
    """Realtime: the simulated robot behind a driver that rate-limits against τ_J_d (fci_bridge's guard,
    franka_ros2); lockstep loses no command and keeps FCI's strict rule; a user's bridge_params win."""
    def bridge(timing, **kw):
        specs = sim_graph("adbsmc", "impact", 1.0, timing, 0.001, [0.0] * 7, [f"j{i}" for i in range(7)], "/tmp/x", **kw)
        return {s.key: s for s in specs}["bridge"].parameters

    assert bridge("realtime")["rate_limiter"] is True
    assert "rate_limiter" not in bridge("lockstep")  # the node's default: strict
    from adbsmc_ros.fci.rules import FCI_SCHEMA

    assert FCI_SCHEMA.defaults().rate_limiter is False
    assert bridge("realtime", bridge_params={"rate_limiter": False})["rate_limiter"] is False
