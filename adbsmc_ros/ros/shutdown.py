"""The nodes' shutdown contract (docs/nodes.md, "Stopping a node"): SIGINT and SIGTERM only set a stop flag.

Every node process installs :data:`STOP`'s handler as early as it can: importing this module (each node
module's first import) installs it when the process runs a node (``python -m`` one of :data:`NODE_MODULES`, or
one of :data:`NODE_EXECUTABLES`), before numpy, MuJoCo or rclpy load; :func:`~adbsmc_ros.ros.node_main.node_main` then starts
rclpy with its own signal handling off (``SignalHandlerOptions.NO``). Why: rclpy's handler chains to Python's,
which raises KeyboardInterrupt at whatever bytecode the main thread runs — inside rclpy's service.py while the
executor tears down (an exception thrown through C++: "Fatal Python error: Aborted") — and it shuts the
context down from its own thread, so a publish racing it fails ("publisher's context is invalid": exit 1).
Here a signal never raises: the node's loop sees :attr:`StopRequest.requested` at its next wait and ends,
``finish`` writes the summary, the node is destroyed, rclpy is shut down by the main thread, exit 0. A second
signal while stopping is ignored (only counted): the supervisor escalates to SIGKILL after a bounded wait.

Only ``signal`` and ``threading`` are imported: this module is loaded before numpy, MuJoCo or rclpy.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Callable

__all__ = ["NODE_EXECUTABLES", "NODE_MODULES", "STOP", "StopRequest", "stop_requested"]

#: the node modules (``python -m``) and console scripts (setup.py) whose processes get the handler at import
NODE_MODULES = frozenset({"sim_bridge.mujoco_bridge", "adbsmc_ros.nodes.controller_node", "adbsmc_ros.nodes.injector_node",
                          "adbsmc_ros.nodes.recorder_node", "adbsmc_ros.hardware.fci_bridge"})
NODE_EXECUTABLES = frozenset({"mujoco_bridge", "adbsmc_controller", "disturbance_injector", "bag_recorder", "fci_bridge"})


class StopRequest:
    """The process's stop request: set once by the first SIGINT/SIGTERM, never raising in the interrupted code.

    ``on_stop(fn)`` registers ``fn()`` to run (from the handler, so it must only set flags) when the stop is
    requested — at once when it already was."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.requested = False
        self.signals: list[int] = []  # every signal received (the later ones were ignored)
        self.installed = False
        self._callbacks: list[Callable[[], None]] = []

    def install(self) -> bool:
        """Install the handler for SIGINT and SIGTERM (main thread only; elsewhere, e.g. a test calling a node's
        ``main`` from a thread, nothing is changed). Idempotent."""
        if threading.current_thread() is not threading.main_thread():
            return False
        for sig in self.SIGNALS:
            signal.signal(sig, self._handler)
        self.installed = True
        return True

    def finished(self) -> None:
        """The node is done (summary written, rclpy shut down): SIGINT and SIGTERM are ignored from now on. Python's
        exit restores the default action of every signal it handles — a late second SIGINT would then kill the
        exiting process (exit -2) — but keeps an ignored one ignored. (SIGKILL still ends a hung exit.)"""
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                signal.signal(sig, signal.SIG_IGN)

    def request(self) -> None:
        """Request the stop (what the first signal does; also e.g. a bridge's own ``duration``)."""
        if self.requested:
            return
        self.requested = True
        for fn in list(self._callbacks):
            try:
                fn()
            except Exception:  # a callback must not turn the signal into an exception in the interrupted code
                pass

    def on_stop(self, fn: Callable[[], None]) -> None:
        self._callbacks.append(fn)
        if self.requested:
            fn()

    def __call__(self) -> bool:
        return self.requested

    def _handler(self, signum, frame) -> None:
        self.signals.append(int(signum))  # (no print here: a write re-entering a buffered stream raises)
        self.request()  # a second signal finds the stop requested: nothing more happens

    def describe(self) -> str:
        """One line for the node's log, '' when no signal came."""
        if not self.signals:
            return ""
        names = [signal.Signals(s).name for s in self.signals]
        extra = f"; {len(names) - 1} later signal(s) ignored ({', '.join(names[1:])})" if len(names) > 1 else ""
        return f"stop requested by {names[0]}{extra}"


#: the one stop request of this process
STOP = StopRequest()


def stop_requested() -> bool:
    """True once SIGINT/SIGTERM asked this process to stop."""
    return STOP.requested


def _node_process() -> bool:
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    return (spec is not None and spec.name in NODE_MODULES) or (
        spec is None and os.path.basename(sys.argv[0] if sys.argv else "") in NODE_EXECUTABLES)


if _node_process():
    STOP.install()
