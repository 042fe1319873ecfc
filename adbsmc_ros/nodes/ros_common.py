"""ROS helpers shared by every node (``adbsmc_controller``, ``disturbance_injector``, ``bag_recorder``,
``mujoco_bridge``): parameter declaration from a :class:`~adbsmc_ros.core.params.Schema`, ``--help``
text, the common ``main``, and stamps.

rclpy is imported inside the functions only, so that importing this module (e.g. for
:func:`time_of_stamp` in the offline runner's tests) needs no ROS installation.
"""
from __future__ import annotations

import argparse
import gc
import sys
from typing import Any, Callable, Mapping

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Params, Schema

__all__ = ["ROS_RESERVED", "STEP_LABEL", "U32", "stamp_ns", "set_stamp", "time_of_stamp", "ros_default", "plain",
           "param_descriptor", "declare_schema", "declare_value", "ParameterGuard", "shared_only_names", "help_text",
           "node_main"]

#: layout.dim[0].label of a Float64MultiArray tagged with the step k of the state it answers
#: (the bridge's command / disturbance convention, ignored by ros2_control)
STEP_LABEL = "step"
#: the step tag lives in layout.data_offset (uint32): k mod 2³²
U32 = 0xFFFFFFFF
#: parameters every rclpy node has (or may be given) besides its own schema
ROS_RESERVED = ("use_sim_time", "start_type_description_service")


# -- stamps ------------------------------------------------------------------------------------

def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time → integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(stamp, t_ns: int) -> None:
    """Write integer nanoseconds ``t_ns`` ≥ 0 into a builtin_interfaces/Time in place."""
    stamp.sec = t_ns // 1_000_000_000
    stamp.nanosec = t_ns % 1_000_000_000


def time_of_stamp(t_ns: int, t0_ns: int) -> float:
    """Controller time [s] of a state stamped ``t_ns`` when the first state was stamped ``t0_ns``.

    The integer difference is split into (sec, nanosec) and converted as ``sec + nanosec·1e-9``,
    exactly as :func:`adbsmc_ros.experiments.offline_panda.sim_time` converts k·control_dt: in sim
    (first stamp 0) both runners feed the controller bit-identical times.
    """
    d = int(t_ns) - int(t0_ns)
    return float(d // 1_000_000_000) + float(d % 1_000_000_000) * 1e-9


# -- parameters --------------------------------------------------------------------------------

def ros_default(value: Any) -> Any:
    """A schema default as rclpy takes it (lists, not tuples or arrays)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


def plain(value: Any) -> Any:
    """A parameter value from rclpy as plain Python (array.array / tuple → list)."""
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return list(value)
    return value


#: the node's own command line (set by :func:`node_main`): where ``--params-file`` sections come from
_ARGV: list[str] = []

_FLOAT_MAX = sys.float_info.max
_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1


def param_descriptor(prm: Param, read_only: bool = True, prefix: str = ""):
    """rcl_interfaces/ParameterDescriptor of ``prm``: description, unit and allowed range, read_only.

    Scalars with a bound carry it in ``floating_point_range`` / ``integer_range`` (inclusive in ROS;
    an open bound such as ``(0, …]`` is shown in ``additional_constraints`` and enforced by the node's
    set-callback); vectors give their size and per-element range in ``additional_constraints``.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    unit = f" [{prm.unit}]" if prm.unit else ""
    d = ParameterDescriptor(name=prefix + prm.name, description=f"{prm.description}{unit}",
                            additional_constraints=prm.range_text(), read_only=bool(read_only))
    if prm.size is None and (prm.lo is not None or prm.hi is not None):
        if prm.kind is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(prm.lo) if prm.lo is not None else -_FLOAT_MAX,
                to_value=float(prm.hi) if prm.hi is not None else _FLOAT_MAX, step=0.0)]
        elif prm.kind is int:
            d.integer_range = [IntegerRange(from_value=int(prm.lo) if prm.lo is not None else _INT_MIN,
                                            to_value=int(prm.hi) if prm.hi is not None else _INT_MAX, step=0)]
    return d


def _param_files(argv) -> list[str]:
    files, it = [], iter(argv)
    for a in it:
        if a == "--params-file":
            files.append(next(it, ""))
    return [f for f in files if f]


def _cli_names(argv) -> set[str]:
    names, it = set(), iter(argv)
    for a in it:
        if a in ("-p", "--param"):
            kv = next(it, "")
            if ":=" in kv:
                names.add(kv.split(":=", 1)[0])
    return names


def shared_only_names(node_name: str, argv=None) -> set[str]:
    """Parameter names that reach this node only from a ``/**`` section of a ``--params-file``.

    A graph-wide file has node-named sections (rcl gives each node its own) and ``/**`` for what
    all nodes share; a shared key a node does not know is not a mistake of that node, so it is
    ignored (and logged). Names from the node's own section or ``-p`` stay strict.
    """
    from adbsmc_ros.core.params import flatten

    import yaml

    argv = (_ARGV or sys.argv) if argv is None else argv
    shared, own = set(), set(_cli_names(argv))
    own_keys = {node_name, "/" + node_name.lstrip("/")}
    for path in _param_files(argv):
        try:
            with open(path, encoding="utf-8") as fh:
                doc = yaml.safe_load(fh) or {}
        except (OSError, yaml.YAMLError):
            continue  # rcl reports an unreadable file itself
        if not isinstance(doc, Mapping):
            continue
        for section, body in doc.items():
            if not isinstance(body, Mapping) or not isinstance(body.get("ros__parameters"), Mapping):
                continue
            names = set(flatten(body["ros__parameters"]))
            if section == "/**":
                shared |= names
            elif section in own_keys:
                own |= names
    return shared - own


def declare_schema(node, schema: Schema, n_joints: int | None = None, defaults: Mapping[str, Any] | None = None,
                   extra_ok: Callable[[str], bool] = lambda name: False,
                   unknown_hint: str = "", dynamic: tuple[str, ...] | set[str] = ()) -> tuple[Params, dict[str, Any]]:
    """Validate and declare every parameter of ``schema`` on ``node``; return (Params, extra overrides).

    Values: the node's override (``-p``, ``--params-file``) else ``defaults`` else the schema's
    default, validated by the schema first (a :class:`ParameterError` names the parameter and what
    is allowed), then declared with that value, a typed :func:`param_descriptor` and
    ``read_only`` unless the name is in ``dynamic`` (the node then applies runtime changes through
    :class:`ParameterGuard`). Overrides outside the schema: those ``extra_ok`` accepts are returned;
    those that only come from a ``/**`` section are ignored (logged); any other is an error.
    """
    defaults = dict(defaults or {})
    overrides = getattr(node, "_parameter_overrides", {})
    values = {}
    for prm in schema.params:
        if prm.name in overrides:
            values[prm.name] = plain(overrides[prm.name].value)
        elif prm.name in defaults:
            values[prm.name] = plain(ros_default(defaults[prm.name]))
    params = schema.resolve(values, n_joints=n_joints)
    for prm in schema.params:
        declare_value(node, prm.name, prm, params[prm.name], read_only=prm.name not in dynamic)
    extras, unknown, ignored = {}, [], []
    shared = None
    for name, prm in overrides.items():
        if name in schema.names or name in ROS_RESERVED or name.startswith("qos_overrides."):
            continue
        if extra_ok(name):
            extras[name] = plain(prm.value)
            continue
        if shared is None:
            shared = shared_only_names(node.get_name())
        (ignored if name in shared else unknown).append(name)
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(map(repr, sorted(unknown)))} for {node.get_name()}; "
                             f"see '{node.get_name()} --help'{unknown_hint}")
    if ignored:
        node.get_logger().info(f"ignoring shared (/**) parameters this node does not use: {', '.join(sorted(ignored))}")
    return params, extras


def declare_value(node, name: str, prm: Param, value: Any, read_only: bool = True) -> None:
    """Declare ``name`` with an already validated ``value`` (the override is not re-read)."""
    v = ros_default(value)
    prefix = name[: len(name) - len(prm.name)]
    if isinstance(v, list) and not v:  # an empty array has no type: declare it dynamically typed
        d = param_descriptor(prm, read_only, prefix)
        d.dynamic_typing = True
        node.declare_parameter(name, v, d, ignore_override=True)
        return
    if prm.kind is float:
        v = [float(x) for x in v] if isinstance(v, list) else float(v)
    node.declare_parameter(name, v, param_descriptor(prm, read_only, prefix), ignore_override=True)


class ParameterGuard:
    """The node's set-parameters callback: validate every change against the schema, then apply it.

    ``specs``: declared name → (:class:`Param`, joint count or None) of the parameters that may change
    at runtime (the others are ``read_only`` in their descriptor, which rclpy enforces before this
    callback). ``current``: their values now. ``apply(changes)`` receives the validated new values
    (name → value) and applies them, or raises :class:`ParameterError` to reject; ``check(values)``
    sees the full candidate set first (cross-parameter rules). Names not in ``specs`` (``use_sim_time``,
    …) pass. A rejection carries the reason that ``ros2 param set`` prints.
    """

    def __init__(self, specs: Mapping[str, tuple[Param, int | None]], current: Mapping[str, Any],
                 apply: Callable[[dict[str, Any]], None], check: Callable[[dict[str, Any]], None] | None = None):
        self.specs = dict(specs)
        self.current = dict(current)
        self.apply = apply
        self.check = check
        self.accepted = 0
        self.rejected = 0

    def __call__(self, parameters):
        from rcl_interfaces.msg import SetParametersResult

        changes = {}
        try:
            for prm in parameters:
                spec = self.specs.get(prm.name)
                if spec is None:
                    continue
                param, n = spec
                changes[prm.name] = param.validate(plain(prm.value), n, prm.name[: len(prm.name) - len(param.name)])
            if changes:
                if self.check is not None:
                    self.check({**self.current, **changes})
                self.apply(changes)
        except (ParameterError, ValueError) as exc:
            self.rejected += 1
            return SetParametersResult(successful=False, reason=str(exc))
        self.current.update(changes)
        self.accepted += 1
        return SetParametersResult(successful=True)

    def install(self, node) -> "ParameterGuard":
        node.add_on_set_parameters_callback(self)
        return self


# -- command line ------------------------------------------------------------------------------

def help_text(name: str, doc: str, schema: Schema, more: str = "") -> str:
    """``--help``: the first paragraph of the node's docstring, usage, the parameter table, ``more``.

    The table is :func:`adbsmc_ros.nodes.parameter_docs.node_table` (the one in docs/parameters.md:
    every declared parameter, with its runtime column) for the package's nodes, else the schema's.
    """
    first = (doc or "").split("\n\n")[0]
    try:
        from adbsmc_ros.nodes.parameter_docs import NODES, node_table

        table = node_table(name) if name in NODES else schema.describe()
    except ImportError:  # pragma: no cover - a partial install
        table = schema.describe()
    return (f"{first}\n\nusage: {name} [--help] [--ros-args -p name:=value ... | --params-file FILE]\n\n"
            f"Parameters (docs/parameters.md):\n\n{table}\n{more}")


def node_main(name: str, argv, help_fn: Callable[[], str], make: Callable[[], Any], loop: Callable[[Any, Any], Any],
              finish: Callable[[Any], None] = lambda obj: None, signal_handlers: bool = True) -> int:
    """Common ``main``: --help, rclpy init, build the node object, run its loop, clean shutdown.

    ``make()`` returns an object with a ``.node`` (the rclpy Node); then ``gc.freeze()``;
    ``loop(obj, executor)`` runs it (an EventsExecutor with the node added) and may return an exit code; ``finish(obj)`` runs last,
    also after Ctrl-C or an exception.
    Exit codes: 0 normal end (also after Ctrl-C / SIGTERM), 2 invalid parameter, 1 other start error,
    or what ``loop`` returned.
    """
    argv = list(sys.argv if argv is None else argv)
    _ARGV[:] = argv
    from rclpy.utilities import remove_ros_args

    parser = argparse.ArgumentParser(prog=name, add_help=False)
    parser.add_argument("-h", "--help", action="store_true")
    args, rest = parser.parse_known_args(remove_ros_args(argv)[1:])
    if args.help:
        print(help_fn())
        return 0
    if rest:
        print(f"{name}: unexpected arguments {rest} (ROS parameters go after --ros-args)", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.ALL if signal_handlers
               else SignalHandlerOptions.NO)
    obj = None
    code = 0
    try:
        obj = make()
        executor = EventsExecutor()
        executor.add_node(obj.node)
        # start-up objects (rclpy, numpy, pinocchio, mujoco, the node) to the permanent generation: a full
        # collection in the 1 kHz loop then walks only what the loop allocated (otherwise ~ms pauses)
        gc.collect()
        gc.freeze()
        try:
            rc = loop(obj, executor)
            if isinstance(rc, int):
                code = rc
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
    except ParameterError as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr, flush=True)
        code = 2
    except KeyboardInterrupt:
        pass
    finally:
        if obj is not None:
            try:
                finish(obj)
            finally:
                obj.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
