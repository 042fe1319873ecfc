"""ROS helpers shared by every node (``adbsmc_controller``, ``disturbance_injector``, ``bag_recorder``,
``mujoco_bridge``): parameter declaration from a :class:`~adbsmc_ros.core.params.Schema`, ``--help``
text, the common ``main``, and stamps.

rclpy is imported inside the functions only, so that importing this module (e.g. for
:func:`time_of_stamp` in the offline runner's tests) needs no ROS installation.
"""
from __future__ import annotations

import sys
from typing import Any, Callable, Mapping

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Params, Schema

__all__ = ["ROS_RESERVED", "set_node_argv",
           "ros_default", "plain", "param_descriptor", "parameter_table", "declare_schema", "declare_value",
    "ParameterGuard", "shared_only_names"]

#: parameters every rclpy node has (or may be given) besides its own schema
ROS_RESERVED = ("use_sim_time", "start_type_description_service")


# -- stamps ------------------------------------------------------------------------------------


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


#: the node's own command line (set by :func:`set_node_argv`, from ``node_main``): where ``--params-file``
#: sections come from
_ARGV: list[str] = []


def set_node_argv(argv) -> None:
    """The node's own command line, for the parameter files' sections (``node_main`` sets it)."""
    _ARGV[:] = list(argv)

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


def _cli_names(argv, node_name: str = "") -> set[str]:
    """Names given with ``-p name:=v`` or, for this node, ``-p node:name:=v``."""
    names, it = set(), iter(argv)
    for a in it:
        if a in ("-p", "--param"):
            kv = next(it, "")
            if ":=" in kv:
                name = kv.split(":=", 1)[0]
                node, sep, rest = name.partition(":")
                if sep and node.lstrip("/") == node_name.lstrip("/"):
                    name = rest
                names.add(name)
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
    shared, own = set(), set(_cli_names(argv, node_name))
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


# -- the parameter table of --help and docs/parameters.md ------------------------------------------

PARAMETER_TABLE_HEAD = ("| parameter | type | default | allowed | runtime | description |", "|---|---|---|---|---|---|")


def parameter_table(rows) -> str:
    """The Markdown table of a node's parameters; ``rows``: (declared name, Param, settable at runtime,
    default in effect or None for the Param's). The same table is ``--help``'s and docs/parameters.md's."""
    out = list(PARAMETER_TABLE_HEAD)
    for row in rows:
        name, prm, runtime = row[:3]
        default = row[3] if len(row) > 3 and row[3] is not None else prm.default
        kind = prm.kind.__name__ + ("[]" if prm.size is not None else "")
        out.append(f"| `{name}` | {kind} | `{ros_default(default)!r}` | {prm.range_text()} | "
                   f"{'**set at runtime**' if runtime else 'read-only'} | {prm.description} |")
    return "\n".join(out)
