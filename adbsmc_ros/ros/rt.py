"""Realtime scheduling for a node process: SCHED_FIFO priority and CPU affinity, where permitted.

Every node declares :data:`RT_PARAMS` (``rt_priority``: 0 = off; ``cpu_affinity``: taskset syntax, '' =
all; read-only) and calls :func:`apply_realtime_params` once its rclpy node exists (so the middleware's
threads are set too). Where the OS refuses (no ``CAP_SYS_NICE``/``rtprio`` limit, a container, CPUs
outside the allowed set) the node logs ONE warning and runs normally; a malformed CPU list is a
:class:`~adbsmc_ros.core.params.ParameterError`. Granting it on a PREEMPT_RT machine (as for libfranka:
``@realtime - rtprio 99`` in ``/etc/security/limits.conf``): docs/hardware.md.

One thread is left at the ordinary policy (pinned like the others): Fast DDS's asynchronous sender
(``dds.asyn.*``), which retries what a RELIABLE writer could not deliver in a loop that never sleeps — at
SCHED_FIFO on the loop's CPU it starved the loop thread (docs/ros_graph.md, "QoS of the loop").
"""
from __future__ import annotations

import os
import threading
from collections.abc import Mapping, Sequence

from adbsmc_ros.core.params import Param, ParameterError

__all__ = ["fifo_permitted", "FIFO_PROBE", "apply_realtime", "apply_realtime_params", "parse_cpus", "RT_PRIORITY_MAX", "RT_PRIORITY", "CPU_AFFINITY",
           "RT_PARAMS", "ORDINARY_THREADS"]

RT_PRIORITY_MAX = 99  # SCHED_FIFO priorities on Linux are 1..99

#: the two realtime parameters every node declares (the same objects in every node's schema)
RT_PRIORITY = Param("rt_priority", int, 0, "", "SCHED_FIFO priority of every thread of the node process but the "
                    "middleware's asynchronous sender, set at start-up (0: off; e.g. 80 on a PREEMPT_RT machine); where "
                    "not permitted the node warns once and runs normally (adbsmc_ros/ros/rt.py)", lo=0, hi=RT_PRIORITY_MAX)
CPU_AFFINITY = Param("cpu_affinity", str, "", "", "CPUs to pin every thread of the node process to, set at start-up; "
                     "taskset syntax ('2', '2-3', '0,2'; '' = all); CPUs the OS does not allow: one warning, runs "
                     "normally; a malformed list is an error")
RT_PARAMS = (RT_PRIORITY, CPU_AFFINITY)


def parse_cpus(text: str) -> list[int]:
    """CPU list in taskset's syntax: ``''`` → ``[]``, ``'2'``, ``'0,2'``, ``'2-3'``, ``'0,2-3'``.

    Raises ``ValueError`` naming the bad element."""
    cpus: list[int] = []
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"cpu list {text!r}: {part!r} is not a CPU number or range a-b") from None
        if a < 0 or b < a:
            raise ValueError(f"cpu list {text!r}: {part!r} is not a valid CPU number or range a-b (a <= b, >= 0)")
        cpus.extend(range(a, b + 1))
    return sorted(set(cpus))


def _threads() -> list[int]:
    """Thread ids of this process (the calling thread first), from /proc/self/task."""
    me = threading.get_native_id()
    try:
        others = [int(t) for t in os.listdir("/proc/self/task") if int(t) != me]
    except OSError:  # pragma: no cover - no procfs
        others = []
    return [me, *others]


#: thread-name prefixes (``/proc/self/task/<tid>/comm``) that never get SCHED_FIFO (see the module docstring)
ORDINARY_THREADS = ("dds.asyn",)


def _thread_name(tid: int) -> str:
    try:
        with open(f"/proc/self/task/{tid}/comm", encoding="utf-8", errors="replace") as fh:
            return fh.read().strip()
    except OSError:
        return ""


def _ignore_gone(fn, tid, *args) -> None:
    """``fn(tid, *args)``; a thread that ended meanwhile (ESRCH) is no error."""
    try:
        fn(tid, *args)
    except ProcessLookupError:
        pass


def apply_realtime(priority: int, cpus: Sequence[int], logger=None) -> dict:
    """Set SCHED_FIFO at ``priority`` (1..99; 0 = off) and pin to ``cpus`` (empty = off) for every
    thread of the calling process, where the OS permits it; otherwise log ONE warning (``logger.warning``, or
    stderr without a logger) and continue.

    Returns what holds afterwards: ``{"priority": int (0 if not SCHED_FIFO), "cpus": sorted list of
    the allowed CPUs, "warning": str or None}``. Invalid arguments (a priority outside 0..99, a
    negative CPU) raise ``ValueError``: those are configuration errors, not missing permissions.
    """
    priority = int(priority)
    if not 0 <= priority <= RT_PRIORITY_MAX:
        raise ValueError(f"realtime priority must be in 0..{RT_PRIORITY_MAX} (0 = off), got {priority}")
    cpus = sorted({int(c) for c in cpus})
    if any(c < 0 for c in cpus):
        raise ValueError(f"CPU numbers must be >= 0, got {cpus}")
    problems = []
    # every thread of the process (the middleware's threads exist already: rclpy.init started them);
    # threads started later inherit policy and affinity from the thread that starts them
    tids = _threads()
    if cpus:
        try:
            for tid in tids:
                _ignore_gone(os.sched_setaffinity, tid, cpus)
        except (OSError, ValueError) as exc:
            allowed = sorted(os.sched_getaffinity(0))
            problems.append(f"CPU affinity {cpus} not applied ({exc}; allowed CPUs: {allowed})")
    if priority:
        try:
            for tid in tids:
                if _thread_name(tid).startswith(ORDINARY_THREADS):
                    continue  # the middleware's busy-retrying sender stays below every realtime thread
                _ignore_gone(os.sched_setscheduler, tid, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            problems.append(f"SCHED_FIFO priority {priority} not applied ({exc}; needs CAP_SYS_NICE or an "
                            f"rtprio limit, see adbsmc_ros/ros/rt.py)")
    warning = None
    if problems:
        warning = "realtime settings ignored, running as an ordinary process: " + "; ".join(problems)
        if logger is not None:
            logger.warning(warning)
        else:
            import sys

            print(f"warning: {warning}", file=sys.stderr, flush=True)
    try:
        fifo = os.sched_getscheduler(0) == os.SCHED_FIFO
        prio = os.sched_getparam(0).sched_priority if fifo else 0
    except (OSError, AttributeError):  # pragma: no cover - non-Linux
        prio = 0
    return {"priority": prio, "cpus": sorted(os.sched_getaffinity(0)), "warning": warning}


def apply_realtime_params(params: Mapping, logger=None) -> dict:
    """A node's :data:`RT_PARAMS` applied: ``params["cpu_affinity"]`` parsed (:func:`parse_cpus`), then
    :func:`apply_realtime` with ``params["rt_priority"]`` — what the OS refuses is ONE warning on
    ``logger``, the node goes on. Call it once the rclpy node exists.

    A malformed ``cpu_affinity`` (or a priority outside 0..99) raises :class:`ParameterError` naming the
    parameter: the node stops with exit 2 (``node_main``)."""
    text = params[CPU_AFFINITY.name]
    try:
        cpus = parse_cpus(text)
    except ValueError as exc:
        raise ParameterError(f"parameter '{CPU_AFFINITY.name}' = {text!r}: {exc}") from None
    priority = params[RT_PRIORITY.name]
    try:
        return apply_realtime(priority, cpus, logger)
    except ValueError as exc:  # the schema's range already holds it; kept for a caller without one
        raise ParameterError(f"parameter '{RT_PRIORITY.name}' = {priority!r}: {exc}") from None


#: a child process's test of SCHED_FIFO: prints "permitted" or "refused" (``python -c FIFO_PROBE``); the child
#: is left at priority 1 only for the instant before it exits
FIFO_PROBE = ("import os\n"
              "try:\n"
              "    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))\n"
              "    print('permitted')\n"
              "except PermissionError:\n"
              "    print('refused')\n")


def fifo_permitted(prefix: Sequence[str] = ()) -> bool:
    """Whether a process started here may take SCHED_FIFO (asked of a child, never of this process);
    ``prefix``: argv before ``-c FIFO_PROBE`` (e.g. ``python -c SETUP`` that drops the capability first)."""
    import subprocess
    import sys

    argv = list(prefix) or [sys.executable]
    out = subprocess.run([*argv, "-c", FIFO_PROBE], capture_output=True, text=True, timeout=60)
    return out.stdout.strip() == "permitted"
