"""The common ``main`` of every node (--help, rclpy init, build, loop, clean shutdown, exit codes)
and the ``--help`` text.
"""
from __future__ import annotations

import argparse
import gc
import sys
from typing import Any, Callable
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.ros.params import parameter_table, set_node_argv


def help_text(name: str, doc: str, rows, more: str = "") -> str:
    """``--help``: the first paragraph of the node's docstring, usage, the parameter table of ``rows``
    (:func:`~adbsmc_ros.ros.params.parameter_table`: the one docs/parameters.md shows), ``more``."""
    first = (doc or "").split("\n\n")[0]
    return (f"{first}\n\nusage: {name} [--help] [--ros-args -p name:=value ... | --params-file FILE]\n\n"
            f"Parameters (docs/parameters.md):\n\n{parameter_table(rows)}\n{more}")


def node_main(name: str, argv, help_fn: Callable[[], str], make: Callable[[], Any], loop: Callable[[Any, Any], Any],
              finish: Callable[[Any], None] = lambda obj: None, signal_handlers: bool = True) -> int:
    """Common ``main``: --help, rclpy init, build the node object, run its loop, clean shutdown.

    ``make()`` returns an object with a ``.node`` (the rclpy Node); then ``gc.freeze()``;
    ``loop(obj, executor)`` runs it (an EventsExecutor with the node added) and may return an exit code; ``finish(obj)`` runs last,
    also after Ctrl-C or an exception.
    Exit codes: 0 normal end (also after Ctrl-C / SIGTERM), 2 invalid parameter, 1 other start error,
    or what ``loop`` returned, or (when that is 0) what ``finish`` returned (4: its summary not written).
    """
    argv = list(sys.argv if argv is None else argv)
    set_node_argv(argv)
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
                rc = finish(obj)
                if isinstance(rc, int) and rc and not code:
                    code = rc
            finally:
                obj.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
