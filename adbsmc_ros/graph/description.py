"""The ROS graphs of this package as plain data: one description for ``adbsmc run`` and the launch files.

``adbsmc run`` (:mod:`adbsmc_ros.graph.run`) starts the nodes of :func:`sim_graph` as processes;
``launch/sim.launch.py`` turns the same :func:`sim_graph` into ``launch_ros`` ``Node`` actions and
``launch/hardware.launch.py`` turns :func:`hardware_graph` into franka_bringup's launch (included),
the ros2_control spawner of the effort controller, our controller, the injector and a
``ros2 bag record``. Nothing here imports rclpy or launch: the description is tested without them
(``test/unit/commands/test_graph_description.py``) and cannot drift from what ``adbsmc run`` starts, because
``adbsmc run`` starts exactly these :class:`NodeSpec`.

A :class:`NodeSpec` is what a ``launch_ros.actions.Node`` needs — package, executable, node name,
parameters (a flat dict of ROS 2 dotted names), remappings — plus the python module ``adbsmc run``
runs with ``python -m`` (the console script of the same entry point) and whether the node is
expected to exit on its own. A :class:`ProcessSpec` is a plain command (``ros2 bag record``, the
controller spawner), an :class:`IncludeSpec` a launch file of another package.
"""
from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from typing import Any

from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.ros.qos import LOOP_DEPTH_LOCKSTEP

__all__ = ["NodeSpec", "ProcessSpec", "IncludeSpec", "sim_graph", "hardware_graph", "PACKAGE", "EXECUTABLES",
           "HARDWARE_BAG_TOPICS", "SIM_PRE_TOPICS", "REALTIME_LOOP_TOPICS",
           "check_params_file", "declared_parameters"]

PACKAGE = "adbsmc_ros"

#: key -> (console script, python module, node name)
EXECUTABLES = {
    "bridge": ("mujoco_bridge", "sim_bridge.mujoco_bridge", "mujoco_bridge"),
    "controller": ("adbsmc_controller", "adbsmc_ros.nodes.controller_node", "adbsmc_controller"),
    "injector": ("disturbance_injector", "adbsmc_ros.nodes.injector_node", "disturbance_injector"),
    "recorder": ("bag_recorder", "adbsmc_ros.nodes.recorder_node", "bag_recorder"),
}

#: publishers the recorder must see before the controller starts (the bridge's and the injector's)
SIM_PRE_TOPICS = ("/joint_states", "/clock", "/diagnostics", "/mujoco_bridge/external_torque_truth",
                  "/mujoco_bridge/disturbance_torque", "/mujoco_bridge/disturbance_wrench")

#: what the bridge's loop publishes: best effort in realtime (adbsmc_ros/ros/qos.py), so readers subscribe best effort
REALTIME_LOOP_TOPICS = ("/joint_states", "/clock", "/diagnostics", "/mujoco_bridge/external_torque_truth")

#: what ``adbsmc report BAG --state-topic /franka/joint_states`` needs from a hardware run
HARDWARE_BAG_TOPICS = ("/franka/joint_states", "/effort_controller/commands", "/adbsmc_controller/reference",
                       "/adbsmc_controller/internals", "/adbsmc_controller/virtual_disturbance")

FRANKA_JOINT_PREFIX = {"fer": "fer_joint", "fr3": "fr3_joint"}


@dataclass(frozen=True)
class NodeSpec:
    """One node of a graph: everything ``launch_ros.actions.Node`` and ``Graph.start_node`` need."""

    key: str
    executable: str
    module: str
    name: str
    parameters: dict[str, Any] = field(default_factory=dict)
    remappings: tuple[tuple[str, str], ...] = ()
    expect_exit: bool = False
    package: str = PACKAGE
    params_files: tuple[str, ...] = ()  # ROS 2 parameter files, read before ``parameters`` (which win)

    def launch_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``launch_ros.actions.Node`` (parameter files first, then the parameters as one
        dict — later entries win, as on the command line; remappings as pairs)."""
        return {"package": self.package, "executable": self.executable, "name": self.name,
                "parameters": [*self.params_files, dict(self.parameters)], "remappings": list(self.remappings),
                "output": "screen"}


@dataclass(frozen=True)
class ProcessSpec:
    """A plain command (``launch.actions.ExecuteProcess``)."""

    key: str
    cmd: tuple[str, ...]


@dataclass(frozen=True)
class IncludeSpec:
    """Another package's launch file (``IncludeLaunchDescription``), with its launch arguments."""

    key: str
    package: str
    launch_file: str  # relative to the package's share/<package>/launch
    arguments: dict[str, str] = field(default_factory=dict)


def _choice(name: str, value: str, allowed) -> str:
    if value not in allowed:
        raise ParameterError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def _node(key: str, parameters: dict, remappings=(), expect_exit: bool = False, params_file: str = "") -> NodeSpec:
    exe, module, name = EXECUTABLES[key]
    return NodeSpec(key, exe, module, name, dict(parameters), tuple(remappings), expect_exit,
                    params_files=(params_file,) if params_file else ())


#: parameters every rclpy node takes besides its own (adbsmc_ros.ros.params.ROS_RESERVED) and their prefix
_ROS_NAMES = ("use_sim_time", "start_type_description_service")
_HELP_ROW = re.compile(r"^\| `([^`]+)` \|", re.M)


@functools.lru_cache(maxsize=None)
def declared_parameters(module: str, python: str = sys.executable) -> frozenset[str]:
    """The parameter names the node ``module`` declares: the first column of its ``--help`` table (the one
    docs/parameters.md is generated from), read from a child process — the description imports no node."""
    out = subprocess.run([python, "-m", module, "--help"], capture_output=True, text=True, timeout=300)
    names = frozenset(_HELP_ROW.findall(out.stdout))
    if out.returncode != 0 or not names:
        raise RuntimeError(f"'{module} --help' gave no parameter table (exit {out.returncode}): {out.stderr[-500:]}")
    return names


def check_params_file(path: str, specs, python: str = sys.executable) -> None:
    """A graph-wide parameter file against the nodes of ``specs``: a key of the shared ``/**`` section that
    no node declares, or a section named after no node of the graph, raises :class:`ParameterError` with
    the key and the nearest declared name (a node ignores shared keys it does not know — so a typo there
    would otherwise only be logged). Node-named sections are each node's own business (exit 2 there)."""
    import difflib

    import yaml

    from adbsmc_ros.core.params import flatten

    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ParameterError(f"parameter file {path!r} cannot be read: {exc}") from None
    if not isinstance(doc, dict):
        raise ParameterError(f"parameter file {path!r}: not a ROS 2 parameter file (sections of ros__parameters)")
    nodes = [s for s in specs if isinstance(s, NodeSpec)]
    sections = {"/**"} | {s.name for s in nodes} | {"/" + s.name for s in nodes}
    for section, body in doc.items():
        if section not in sections:
            near = difflib.get_close_matches(str(section), sorted(sections), n=1, cutoff=0.6)
            raise ParameterError(f"parameter file {path}: section '{section}' names no node of the graph"
                                 + (f" (nearest: '{near[0]}')" if near else "")
                                 + f"; nodes: {', '.join(s.name for s in nodes)}, or '/**' for all")
        if not isinstance(body, dict) or not isinstance(body.get("ros__parameters"), dict):
            raise ParameterError(f"parameter file {path}: section '{section}' has no 'ros__parameters' mapping")
    shared = sorted(flatten(doc["/**"]["ros__parameters"])) if "/**" in doc else []
    if not shared:
        return
    import concurrent.futures

    with concurrent.futures.ThreadPoolExecutor(max_workers=len(nodes)) as pool:
        declared = set().union(*pool.map(lambda s: declared_parameters(s.module, python), nodes))
    unknown = [k for k in shared if k not in declared and k not in _ROS_NAMES and not k.startswith("qos_overrides.")]
    if unknown:
        parts = []
        for k in unknown:
            near = difflib.get_close_matches(k, sorted(declared), n=1, cutoff=0.6)
            parts.append(f"'{k}'" + (f" (nearest declared: '{near[0]}')" if near else ""))
        raise ParameterError(f"parameter file {path}: shared ('/**') key(s) {', '.join(parts)} declared by no node of "
                             f"the graph ({', '.join(s.name for s in nodes)}); see docs/parameters.md")


def sim_graph(controller: str, scenario: str, duration: float, timing: str, control_dt: float, q0, joint_names,
              bag_path: str, summary_path: str = "", config: str = "", bridge_params: dict | None = None,
              injector_params: dict | None = None, controller_params: dict | None = None,
              params_file: str = "") -> list[NodeSpec]:
    """The simulation graph of ``adbsmc run``, in start order: recorder, bridge, injector, controller.

    ``duration`` [s] of sim time, ``control_dt`` [s], ``q0`` [rad] the bridge's initial pose (the
    reference's start), ``joint_names`` of the plant. In lockstep the links are reliable and the
    bridge waits for the disturbance of step k (deterministic: equal to the offline run).
    ``bridge_params`` / ``injector_params`` / ``controller_params`` are added to (and win over) those
    nodes' parameters.
    ``params_file``: a graph-wide ROS 2 parameter file given to every node, checked first
    (:func:`check_params_file`: a typo in ``/**`` stops here, naming the key and the nearest declared
    name); the description's own parameters win over it.
    """
    _choice("timing", timing, ("lockstep", "realtime"))
    if not float(duration) > 0.0:
        raise ParameterError(f"duration must be > 0, got {duration}")
    names = [str(n) for n in joint_names]
    bparams = {"timing": timing, "duration": float(duration), "q0": [float(v) for v in q0],
               "control_dt": float(control_dt), "joint_names": names, "summary_path": summary_path,
               "start_timeout": 120.0}
    if timing == "lockstep":
        # a wall-clock timeout is the only way a lockstep run can differ from offline: make it generous
        # the per-step links to and from the controller and the injector are best effort, as in realtime: no
        # acknowledgements (−2.5 % of the graph's CPU per step on a quiet machine, −18 % at load 3); a state
        # whose answer is lost is republished every state_republish_period and answered again with the same
        # answer (docs/ros_graph.md), so no step is missed and the run still equals the offline one. The
        # recorder's subscriptions stay reliable
        bparams.update({"command_timeout": 10.0, "lockstep_wait_disturbance": True,
                        "disturbance_reliability": "best_effort"})
    else:
        # realtime: the simulated robot behind the driver a user deploys — fci_bridge's command guard and
        # franka_ros2's hardware interface both rate-limit against τ_J_d, the last torque the robot got
        # (libfranka's limitRate). Without it a command lost on a busy machine (the robot reuses the previous
        # torque) and the controller's next one, two smooth-start steps away, trip controller_torque_
        # discontinuity, which the deployed path never sees. Counted (fci.rate_limited, …_after_loss);
        # lockstep loses nothing and keeps the strict rule (a controller's own jump is an error there)
        bparams["rate_limiter"] = True
    bparams.update(bridge_params or {})
    # the controller and the injector take their time from the state's stamp: no /clock stream for them
    # (one delivery fewer per step each). What the controller read of its node clock is off here as it is
    # with sim time: the watchdog (off with sim time by default) and the age check against /clock (the
    # bridge's own states, never older than a step or two in this graph)
    cparams = {"controller": controller, "use_sim_time": False, "watchdog_timeout": 0.0, "max_state_age": 0.0,
               "wait_for_subscribers": 1, "joint_names": names}
    if timing == "lockstep":
        # the recorder, lagging on a loaded machine, still gets every sample resent: the controller's and the
        # injector's writer histories as deep as the bridge's (more steps than a test run has, and more than one
        # 3 s heartbeat at 3 kHz; adbsmc_ros/ros/qos.py)
        cparams["command_depth"] = cparams["record_depth"] = LOOP_DEPTH_LOCKSTEP
    if config:
        cparams["config"] = config
    cparams.update(controller_params or {})
    # the drain ends once the controller's and the injector's topics hold the bridge's last step (control_dt
    # reads a command's step tag), not after a quiet heartbeat period (docs/nodes.md)
    rparams = {"path": bag_path, "use_sim_time": True, "drain_timeout": 30.0, "control_dt": float(control_dt)}
    if timing == "realtime":
        # the realtime loop publishes best effort (adbsmc_ros/ros/qos.py): a reliable reader would not match
        rparams["best_effort_topics"] = ",".join(REALTIME_LOOP_TOPICS)
    pf = os.path.abspath(params_file) if params_file else ""
    specs = [
        # log time = sim time (as `ros2 bag record --use-sim-time`); a lagging recorder drains before it stops
        _node("recorder", rparams, params_file=pf),
        _node("bridge", bparams, expect_exit=True, params_file=pf),
        # states best effort: the realtime bridge publishes them best effort (adbsmc_ros/ros/qos.py: a reliable
        # reader would not match and no disturbance would be injected); in lockstep a lost one is republished
        _node("injector", {"scenario": scenario, "target": "bridge", "use_sim_time": False,
                           "state_reliability": "best_effort",
                           "control_dt": float(control_dt), "joint_names": names, "wait_for_subscribers": 2,
                           **({"output_depth": LOOP_DEPTH_LOCKSTEP} if timing == "lockstep" else {}),
                           **(injector_params or {})}, params_file=pf),
        _node("controller", cparams, params_file=pf),
    ]
    if pf:
        check_params_file(pf, specs)
    return specs


def hardware_graph(controller: str = "adbsmc", scenario: str = "joint_step", arm_id: str = "fr3",
                   robot_ip: str = "172.16.0.2", bag_path: str = "adbsmc_bag", config: str = "",
                   share_dir: str | None = None, franka_launch: str = "franka.launch.py",
                   franka_arguments: dict | None = None) -> list:
    """The hardware graph: franka_bringup (included), the effort controller, controller, injector, bag.

    ``arm_id``: ``fer`` (Panda, libfranka 0.9.x stack) or ``fr3`` (libfranka ≥ 0.10; franka_ros2
    jazzy). Joint names are ``<arm_id>_joint1..7``; states come from ``/franka/joint_states``
    (franka_ros2's joint_state_broadcaster, remapped). The effort controller is a ros2_control
    ``forward_command_controller/ForwardCommandController`` named ``effort_controller`` on the
    effort interface (``config/effort_controller_<arm_id>.yaml``), spawned into franka_bringup's
    controller_manager. The injector adds the scenario through the controller's virtual-disturbance
    input (``target: controller``). ``franka_arguments`` override the include's launch arguments
    (franka_bringup's argument names changed between releases: check yours).
    """
    _choice("arm_id", arm_id, tuple(FRANKA_JOINT_PREFIX))
    names = [f"{FRANKA_JOINT_PREFIX[arm_id]}{i}" for i in range(1, 8)]
    share = share_dir if share_dir is not None else os.path.join("share", PACKAGE)
    effort_yaml = os.path.join(share, "config", f"effort_controller_{arm_id}.yaml")
    states = ("/joint_states", "/franka/joint_states")
    cparams = {"controller": controller, "use_sim_time": False, "joint_names": names, "robot_adds_gravity": True}
    if config:
        cparams["config"] = config
    fargs = {"robot_ip": robot_ip, "arm_id": arm_id, "load_gripper": "false", "use_fake_hardware": "false",
             "use_rviz": "false"}
    fargs.update(franka_arguments or {})
    return [
        IncludeSpec("franka", "franka_bringup", franka_launch, fargs),
        ProcessSpec("effort_controller", ("ros2", "run", "controller_manager", "spawner", "effort_controller",
                                          "--controller-type", "forward_command_controller/ForwardCommandController",
                                          "--param-file", effort_yaml)),
        _node("controller", cparams, remappings=(states,)),
        _node("injector", {"scenario": scenario, "target": "controller", "use_sim_time": False, "joint_names": names},
              remappings=(states,)),
        ProcessSpec("bag", ("ros2", "bag", "record", "-s", "mcap", "-o", bag_path, *HARDWARE_BAG_TOPICS)),
    ]
