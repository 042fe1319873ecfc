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
           "param_descriptor", "declare_schema", "help_text", "node_main"]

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


def param_descriptor(prm: Param):
    """rcl_interfaces/ParameterDescriptor of ``prm``: its description with unit and allowed range."""
    from rcl_interfaces.msg import ParameterDescriptor

    text = f"{prm.description} [{prm.range_text()}]" if prm.description else prm.range_text()
    return ParameterDescriptor(name=prm.name, description=text, dynamic_typing=True)


def declare_schema(node, schema: Schema, n_joints: int | None = None, defaults: Mapping[str, Any] | None = None,
                   extra_ok: Callable[[str], bool] = lambda name: False,
                   unknown_hint: str = "") -> tuple[Params, dict[str, Any]]:
    """Declare every parameter of ``schema`` on ``node`` (defaults possibly replaced), read and validate them.

    Returns (validated Params, extra overrides): overrides for names outside the schema that
    ``extra_ok`` accepts (asked after every parameter is declared). Any other unknown override is a
    :class:`ParameterError` (``unknown_hint`` is appended to its message).
    """
    defaults = dict(defaults or {})
    values = {}
    for prm in schema.params:
        default = ros_default(defaults.get(prm.name, prm.default))
        node.declare_parameter(prm.name, default, param_descriptor(prm))
        v = node.get_parameter(prm.name).value
        if v is None:
            raise ParameterError(f"parameter '{prm.name}' has no value")
        values[prm.name] = plain(v)
    overrides = getattr(node, "_parameter_overrides", {})
    extras, unknown = {}, []
    for name, prm in overrides.items():
        if name in schema.names or name in ROS_RESERVED or name.startswith("qos_overrides."):
            continue
        if extra_ok(name):
            extras[name] = plain(prm.value)
        else:
            unknown.append(name)
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(map(repr, sorted(unknown)))} for {node.get_name()}; "
                             f"see '{node.get_name()} --help'{unknown_hint}")
    return schema.resolve(values, n_joints=n_joints), extras


# -- command line ------------------------------------------------------------------------------

def help_text(name: str, doc: str, schema: Schema, more: str = "") -> str:
    """``--help``: the first paragraph of the node's docstring, usage, the parameter table, ``more``."""
    first = (doc or "").split("\n\n")[0]
    return (f"{first}\n\nusage: {name} [--help] [--ros-args -p name:=value ... | --params-file FILE]\n\n"
            f"Parameters:\n\n{schema.describe()}\n{more}")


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
