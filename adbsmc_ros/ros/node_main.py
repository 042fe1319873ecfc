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
from adbsmc_ros.ros.shutdown import STOP


def help_text(name: str, doc: str, rows, more: str = "") -> str:
    """``--help``: the first paragraph of the node's docstring, usage, the parameter table of ``rows``
    (:func:`~adbsmc_ros.ros.params.parameter_table`: the one docs/parameters.md shows), ``more``."""
    first = (doc or "").split("\n\n")[0]
    return (f"{first}\n\nusage: {name} [--help] [--ros-args -p name:=value ... | --params-file FILE]\n\n"
            f"Parameters (docs/parameters.md):\n\n{parameter_table(rows)}\n{more}")


def node_main(name: str, argv, help_fn: Callable[[], str], make: Callable[[], Any], loop: Callable[[Any, Any], Any],
              finish: Callable[[Any], None] = lambda obj: None) -> int:
    """Common ``main``: --help, rclpy init, build the node object, run its loop, clean shutdown.

    ``make()`` returns an object with a ``.node`` (the rclpy Node); then ``gc.freeze()``;
    ``loop(obj, executor)`` runs it (an EventsExecutor with the node added) until it returns — on its own, or
    once :func:`~adbsmc_ros.ros.shutdown.stop_requested` (SIGINT/SIGTERM) — and may return an exit code;
    ``finish(obj)`` runs last, also after a stop or an exception.
    Signals (docs/nodes.md, "Stopping a node"): the handler of :data:`~adbsmc_ros.ros.shutdown.STOP` (installed
    here — after ``--help`` — if the node's module did not already) only sets the stop flag; rclpy's own handlers are off, so a
    signal never raises inside rclpy nor shuts its context down under the loop; a second signal is ignored.
    A stop requested during start-up skips the loop. rclpy is shut down here, by the main thread, last.
    Exit codes: 0 normal end (also after SIGINT / SIGTERM), 2 invalid parameter, 1 other start error,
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

    STOP.install()  # (a node process has it since its first import) before rclpy: a signal only sets the flag
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    # rclpy's handlers off: they raise KeyboardInterrupt anywhere (an abort when it lands in the executor's C++
    # teardown) and shut the context down from another thread while the loop still publishes (exit 1)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    obj = executor = None
    code = 0
    try:
        obj = make()
        if STOP.requested:  # stopped while starting: no loop, the usual finish and shutdown
            return code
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
                if executor is not None:
                    executor.shutdown()  # here, not in a destructor during the interpreter's exit
                obj.node.destroy_node()
        # (nothing else shuts the context down: no rclpy signal handler; rclpy.shutdown() would also "uninstall"
        # rclpy's handlers, setting SIGINT to SIG_DFL for an instant)
        rclpy.get_default_context().try_shutdown()
        if STOP.signals:
            print(f"{name}: {STOP.describe()}", flush=True)
        STOP.finished()  # a signal from here on would only hit the interpreter's exit: ignored
    return code
