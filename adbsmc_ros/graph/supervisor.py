"""Start a ROS 2 graph as separate processes on a private domain, watch it, stop it cleanly (:class:`Graph`).

::

    with Graph(log_dir="out/run1") as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", params={"timing": "lockstep", "duration": 2.0})
        g.start_node("ctrl", "adbsmc_ros.nodes.controller_node")
        g.wait("bridge", timeout=60)          # raises NodeFailed if any node crashed meanwhile

Promises: a host-wide reserved ``ROS_DOMAIN_ID`` and localhost-only discovery per graph; every node dies
with its parent whatever kills it (a reaper process per graph, ``PR_SET_PDEATHSIG`` from the main thread);
logs per node; leaving the ``with`` block stops every node (one SIGINT, then SIGTERM, SIGKILL after bounded
waits; docs/nodes.md "Stopping a node"). docs/commands.md.

About 600 lines, one job: the domain reservation, the reaper and the node handles are the parts of that one
promise (a graph that cannot outlive its parent), kept together.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import fcntl
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from adbsmc_ros.ros.shutdown import NODE_MODULES

__all__ = ["DomainLock", "Graph", "GraphError", "NodeFailed", "NodeProcess", "domain_id_reserved", "free_domain_id",
           "reserve_domain_id", "ros_param_args"]

#: Default domain ids are drawn from this range (Fast DDS port arithmetic allows ids up to 232).
DOMAIN_RANGE = (100, 230)

_PR_SET_PDEATHSIG = 1

#: the reaper (``python -I -S -c``): reads "+PGID" / "-PGID" lines from the graph; at EOF (the graph's
#: process is gone, or the graph closed normally) SIGTERM to each group left, SIGKILL after the grace
_REAPER = r'''
import os, signal, sys, time
grace = float(sys.argv[1])
groups = set()
for line in sys.stdin:
    line = line.strip()
    if line[:1] in "+-" and line[1:].isdigit():
        (groups.add if line[0] == "+" else groups.discard)(int(line[1:]))

def alive(pgid):
    try:
        os.killpg(pgid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    try:  # a zombie leader whose group is otherwise empty is dead (init reaps it)
        with open(f"/proc/{pgid}/stat") as fh:
            zombie = fh.read().rsplit(")", 1)[-1].split()[0] == "Z"
        with open(f"/proc/{pgid}/task/{pgid}/children") as fh:
            return not (zombie and not fh.read().strip())
    except OSError:
        return True

for sig in (signal.SIGTERM, signal.SIGKILL):
    groups = {g for g in groups if alive(g)}
    for g in groups:
        try:
            os.killpg(g, sig)
        except (ProcessLookupError, PermissionError):
            pass
    end = time.monotonic() + (grace if sig == signal.SIGTERM else 5.0)
    while groups and time.monotonic() < end:
        time.sleep(0.05)
        groups = {g for g in groups if alive(g)}
'''


class GraphError(RuntimeError):
    """A graph operation failed (timeout, unknown node, bad argument)."""


class NodeFailed(GraphError):
    """A node exited unexpectedly (non-zero, or any exit while waiting for readiness)."""

    def __init__(self, name: str, returncode: int | None, log_path: str, tail: str, why: str = ""):
        self.name = name
        self.returncode = returncode
        self.log_path = log_path
        self.tail = tail
        head = f"node '{name}' {why or 'failed'} (exit code {returncode}); log {log_path}"
        super().__init__(f"{head}\n--- last lines of its log ---\n{tail}")


def free_domain_id(rng: random.Random | None = None) -> int:
    """A ROS_DOMAIN_ID in :data:`DOMAIN_RANGE`, random per call (seeded by pid and time)."""
    rng = rng or random.Random(os.getpid() * 1_000_003 + time.monotonic_ns())
    return rng.randint(*DOMAIN_RANGE)


class DomainLock:
    """A held reservation of a ROS_DOMAIN_ID (an ``flock``'ed lock file); :meth:`release` frees it."""

    def __init__(self, domain_id: int, path: str, fh):
        self.domain_id = domain_id
        self.path = path
        self._fh = fh

    @property
    def held(self) -> bool:
        return self._fh is not None

    def release(self) -> None:
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fcntl.flock(fh, fcntl.LOCK_UN)
            finally:
                fh.close()  # the file stays: unlinking it would race with another process locking it

    def __enter__(self) -> DomainLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self):
        try:
            self.release()
        except Exception:
            pass


def _lock_path(domain_id: int) -> str:
    return os.path.join(tempfile.gettempdir(), f"adbsmc_ros_domain_{int(domain_id)}.lock")


def _try_lock(domain_id: int) -> DomainLock | None:
    path = _lock_path(domain_id)
    fh = open(path, "a+")  # not inherited by the node processes (O_CLOEXEC, close_fds)
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        return None
    return DomainLock(int(domain_id), path, fh)


def reserve_domain_id(preferred: int | None = None, rng: random.Random | None = None,
                      domain_range: tuple[int, int] = DOMAIN_RANGE) -> tuple[int, DomainLock]:
    """Reserve a ROS_DOMAIN_ID host-wide: ``(id, lock)``; keep ``lock`` while the id is in use.

    The reservation is an exclusive, non-blocking ``flock`` on ``<tmp>/adbsmc_ros_domain_<id>.lock``:
    ``preferred`` first (if given and free), then the ids of ``domain_range`` in random order; an id
    another process holds is skipped. ``lock.release()`` (or the process ending) frees it; ``lock`` is
    also a context manager. Raises :class:`GraphError` when every id is taken. Only processes that
    reserve through this function are kept apart (a foreign ROS process on the host is not seen).
    """
    candidates = list(range(domain_range[0], domain_range[1] + 1))
    (rng or random.Random(os.getpid() * 1_000_003 + time.monotonic_ns())).shuffle(candidates)
    if preferred is not None:
        candidates = [int(preferred)] + [c for c in candidates if c != int(preferred)]
    for domain_id in candidates:
        lock = _try_lock(domain_id)
        if lock is not None:
            return domain_id, lock
    raise GraphError(f"every ROS_DOMAIN_ID in {domain_range} is reserved by another process "
                     f"(lock files {_lock_path(domain_range[0])} …)")


@contextlib.contextmanager
def domain_id_reserved(preferred: int | None = None):
    """``with domain_id_reserved() as domain_id:`` — :func:`reserve_domain_id`, released on exit."""
    domain_id, lock = reserve_domain_id(preferred)
    try:
        yield domain_id
    finally:
        lock.release()


def _format_param(value: Any) -> str:
    """A value in the ``-p name:=value`` YAML syntax rcl parses."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        # quote strings that YAML would read as another type (numbers, bools, empty)
        if value == "" or re.fullmatch(r"[-+.\d eE]+|true|false|True|False|null|~", value):
            return "'" + value + "'"
        return value
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_format_param(v) for v in value) + "]"
    raise GraphError(f"cannot pass parameter value {value!r} on the command line")


def ros_param_args(params: Mapping[str, Any] | None = None, params_file: str | None = None,
                   remap: Mapping[str, str] | None = None, node: str | None = None) -> list[str]:
    """``--ros-args [--params-file F] -p k:=v ... [-r a:=b]`` (empty list when nothing is given).

    rcl lets the later of two rules of the same scope win, and a node's own section of a file beats
    ``/**`` and plain ``-p`` (which are ``/**`` rules): the file comes first, and with ``node`` the
    parameters are written ``-p node:k:=v`` — then they override the file's section of that node too."""
    out: list[str] = []
    if params_file:
        out += ["--params-file", os.fspath(params_file)]
    prefix = f"{node}:" if node else ""
    for k, v in (params or {}).items():
        out += ["-p", f"{prefix}{k}:={_format_param(v)}"]
    for a, b in (remap or {}).items():
        out += ["-r", f"{a}:={b}"]
    return ["--ros-args"] + out if out else []


try:  # resolved once in the parent: the child between fork and exec must not dlopen (loader locks)
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # pragma: no cover - not Linux
    _PRCTL = None


def _child_setup(parent_pid: int, pdeathsig: bool = True) -> None:  # pragma: no cover - runs in the child
    """Between fork and exec, only async-signal-safe-ish work (Python warns that preexec_fn may deadlock in
    a threaded parent): one prctl through a pre-resolved function pointer, then a parent check. The new
    session comes from Popen's start_new_session."""
    if _PRCTL is not None and pdeathsig:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect: do not start an orphan
        os._exit(1)


def _catches_sigterm(pid: int) -> bool:
    """Process ``pid`` has exec'd and catches SIGTERM (its SigCgt mask): a node's stop handler is installed
    (adbsmc_ros/ros/shutdown.py). Before exec the child still shows its parent's handlers: the cmdline must
    not be this process's any more."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            if fh.read() == _OWN_CMDLINE:
                return False
        with open(f"/proc/{pid}/status") as fh:
            caught = next(int(line.split()[1], 16) for line in fh if line.startswith("SigCgt:"))
    except (OSError, StopIteration, ValueError):
        return False
    return bool(caught & (1 << (signal.SIGTERM - 1)))


try:
    with open("/proc/self/cmdline", "rb") as _fh:
        _OWN_CMDLINE = _fh.read()
except OSError:  # pragma: no cover - not Linux
    _OWN_CMDLINE = b""


@dataclass
class NodeProcess:
    """One started node: its Popen, log file and what the graph knows about it."""

    name: str
    argv: list[str]
    popen: subprocess.Popen
    log_path: str
    started: float
    stopping: bool = False  # set when the graph stops it: its exit code is not a failure
    expect_exit: bool = True  # False: any exit (even 0) before stop() is a failure
    sigint_at: float | None = None  # when the graph sent its one SIGINT (time.monotonic)
    stop_handler: bool = False  # one of our nodes: SIGINT waits (bounded) until its stop handler is installed
    escalations: list[str] = field(default_factory=list)  # "SIGTERM", "SIGKILL": sent because it did not stop
    _log_fh: Any = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def running(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        try:
            with open(self.log_path, encoding="utf-8", errors="replace") as fh:
                return fh.read()
        except FileNotFoundError:
            return ""

    def tail(self, lines: int = 40) -> str:
        return "\n".join(self.output().splitlines()[-lines:])


class Graph:
    """A set of node processes on one private ROS domain; a context manager.

    Parameters
    ----------
    domain_id:
        ``ROS_DOMAIN_ID`` for every node; ``None`` reserves a free one with :func:`reserve_domain_id`
        (held until :meth:`stop_all` / leaving the ``with`` block / :meth:`close`). A given id is used as
        is, and reserved too when no other graph holds it (so automatic ids avoid it).
    log_dir:
        Folder for ``<name>.log``; ``None`` makes a temporary folder (kept after the run).
    env:
        Extra environment for every node (on top of ``os.environ`` and the isolation variables).
    python:
        Interpreter for :meth:`start_node` (default: the running one, i.e. the venv's).
    legacy_localhost_only:
        Also set ``ROS_LOCALHOST_ONLY=1`` (needed on Humble; deprecated and noisy on Jazzy).
    stop_timeout:
        Seconds to wait after the one SIGINT, and again after SIGTERM, before escalating (reported:
        ``NodeProcess.escalations`` and a line on stderr); a second SIGINT is never sent.
    argv_prefix:
        Prepended to every started command, e.g. ``nsenter --net=/proc/PID/ns/net --`` to run the
        nodes in another network namespace (the franka-sim peer's; the prefix must exec in place).
    reap_grace:
        Seconds the reaper waits after SIGTERM before SIGKILL, when this process died without stopping
        its nodes (the recorder closes its bag in that time).
    """

    def __init__(self, domain_id: int | None = None, log_dir: str | os.PathLike | None = None,
                 env: Mapping[str, str] | None = None, python: str | None = None,
                 legacy_localhost_only: bool = False, stop_timeout: float = 5.0,
                 argv_prefix: Sequence[str] = (), reap_grace: float = 5.0):
        if domain_id is not None and not (0 <= int(domain_id) <= 232):
            raise GraphError(f"domain_id must be in [0, 232], got {domain_id}")
        if domain_id is None:
            self.domain_id, self._domain_lock = reserve_domain_id()
        else:
            self.domain_id = int(domain_id)
            self._domain_lock = _try_lock(self.domain_id)  # None: another graph holds it; used anyway
        self.log_dir = os.fspath(log_dir) if log_dir is not None else tempfile.mkdtemp(prefix="adbsmc_graph_")
        os.makedirs(self.log_dir, exist_ok=True)
        self.python = python or sys.executable
        self.stop_timeout = float(stop_timeout)
        self.argv_prefix = [os.fspath(a) for a in argv_prefix]
        self.nodes: dict[str, NodeProcess] = {}
        self.reap_grace = float(reap_grace)
        self._reaper = None  # (Popen, write end of its pipe), started with the first node
        base = dict(os.environ)
        base.pop("ROS_LOCALHOST_ONLY", None)
        base.update({
            "ROS_DOMAIN_ID": str(self.domain_id),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_STATIC_PEERS": "",
            "PYTHONUNBUFFERED": "1",
            "RCUTILS_COLORIZED_OUTPUT": "0",
        })
        if legacy_localhost_only:
            base["ROS_LOCALHOST_ONLY"] = "1"
        base.update(env or {})
        self.env = base

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> Graph:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def close(self) -> None:
        """Stop every node and release the domain id (what leaving the ``with`` block does)."""
        try:
            self.stop_all()
        finally:
            self._close_reaper()
            self.release_domain()

    # -- the reaper (the nodes die with this process) -----------------------------------------
    def _tell_reaper(self, line: str) -> None:
        if self._reaper is None:
            r, w = os.pipe()  # both ends close-on-exec: no node inherits the write end
            try:
                proc = subprocess.Popen([sys.executable, "-I", "-S", "-c", _REAPER, repr(self.reap_grace)], stdin=r,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                                        close_fds=True)
            finally:
                os.close(r)
            self._reaper = (proc, os.fdopen(w, "w", buffering=1))
        try:
            self._reaper[1].write(line + "\n")
        except (OSError, ValueError):  # the reaper is gone (killed): PDEATHSIG and stop() still hold
            pass

    def _close_reaper(self) -> None:
        reaper, self._reaper = self._reaper, None
        if reaper is not None:
            proc, fh = reaper
            try:
                fh.close()  # EOF: it kills what is still listed (nothing, after stop_all) and exits
            except OSError:
                pass
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:  # pragma: no cover - it only sleeps and signals
                proc.kill()

    @contextlib.contextmanager
    def participant(self, name: str):
        """An rclpy participant in *this* process on the graph's domain, localhost-only like the nodes
        (a test's listener, ``adbsmc replay``'s feeder): yields ``(node, executor)``. The discovery
        variables are set for the participant's creation and restored on exit, with its context.
        SingleThreadedExecutor: the EventsExecutor calls ``faulthandler.enable()``, which fails where
        stderr has no file descriptor (pytest's capture)."""
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": ""}
        saved = {k: os.environ.get(k) for k in (*env, "ROS_LOCALHOST_ONLY")}
        os.environ.update(env)
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        ctx = Context()
        rclpy.init(context=ctx, domain_id=self.domain_id)
        try:
            node = rclpy.create_node(name, context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            yield node, ex
        finally:
            rclpy.shutdown(context=ctx)
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def release_domain(self) -> None:
        """Give the reserved ROS_DOMAIN_ID back (only once no node of this graph runs any more)."""
        lock, self._domain_lock = getattr(self, "_domain_lock", None), None
        if lock is not None:
            lock.release()

    def __del__(self):  # last resort: never leave processes behind
        try:
            for node in self.nodes.values():
                if node.running():
                    os.killpg(node.pid, signal.SIGKILL)
        except Exception:
            pass
        try:
            self.release_domain()
        except Exception:
            pass

    # -- starting --------------------------------------------------------------------------
    def start(self, name: str, argv: Sequence[str], env: Mapping[str, str] | None = None,
              cwd: str | None = None, expect_exit: bool = True) -> NodeProcess:
        """Start ``argv`` as node ``name``; output to ``<log_dir>/<name>.log``.

        ``expect_exit=False`` marks a node that should run until stopped: exiting on its own,
        even with code 0, counts as a failure.
        """
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise GraphError(f"node name {name!r} must be a plain file name")
        if name in self.nodes and self.nodes[name].running():
            raise GraphError(f"node '{name}' is already running")
        self.check()
        argv = [*self.argv_prefix, *argv]
        log_path = os.path.join(self.log_dir, f"{name}.log")
        fh = open(log_path, "w", encoding="utf-8")
        fh.write(f"# {' '.join(argv)}\n# ROS_DOMAIN_ID={self.domain_id}\n")
        fh.flush()
        full_env = dict(self.env)
        full_env.update(env or {})
        self._tell_reaper("")  # the reaper runs before any node does
        # PR_SET_PDEATHSIG follows the forking *thread*: only from the main thread (the reaper covers the rest)
        pdeathsig = threading.current_thread() is threading.main_thread()
        try:
            popen = subprocess.Popen(
                list(argv), stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT,
                env=full_env, cwd=cwd, preexec_fn=functools.partial(_child_setup, os.getpid(), pdeathsig),
                start_new_session=True, close_fds=True,
            )
        except Exception:
            fh.close()
            raise
        self._tell_reaper(f"+{popen.pid}")
        node = NodeProcess(name, list(argv), popen, log_path, time.monotonic(), expect_exit=expect_exit,
                           _log_fh=fh)
        self.nodes[name] = node
        return node

    def start_node(self, name: str, module: str, params: Mapping[str, Any] | None = None,
                   params_file: str | None = None, remap: Mapping[str, str] | None = None,
                   args: Iterable[str] = (), node_name: str | None = None, **kwargs) -> NodeProcess:
        """Start ``python -m module [args] --ros-args -p k:=v ...`` as node ``name``; ``node_name`` (the ROS
        node's name) makes ``params`` win over that node's section of ``params_file`` (:func:`ros_param_args`)."""
        argv = [self.python, "-m", module, *args, *ros_param_args(params, params_file, remap, node_name)]
        node = self.start(name, argv, **kwargs)
        node.stop_handler = module in NODE_MODULES
        return node

    # -- watching --------------------------------------------------------------------------
    def _get(self, name: str) -> NodeProcess:
        try:
            return self.nodes[name]
        except KeyError:
            raise GraphError(f"no node '{name}' in this graph (have: {', '.join(self.nodes)})") from None

    def _is_failure(self, node: NodeProcess) -> bool:
        rc = node.popen.poll()
        if rc is None or node.stopping:
            return False
        return rc != 0 or not node.expect_exit

    def poll_failures(self) -> list[NodeFailed]:
        """Nodes that exited on their own with a failure (not stopped by the graph)."""
        return [NodeFailed(n.name, n.returncode, n.log_path, n.tail(),
                           "exited" if n.returncode == 0 else "crashed")
                for n in self.nodes.values() if self._is_failure(n)]

    def check(self) -> None:
        """Raise :class:`NodeFailed` for the first failed node (the others keep running)."""
        failures = self.poll_failures()
        if failures:
            raise failures[0]

    def wait(self, name: str, timeout: float, poll: float = 0.02) -> int:
        """Wait until node ``name`` exits; return its exit code.

        Raises :class:`NodeFailed` if it (or any other node) fails meanwhile, :class:`GraphError`
        on timeout.
        """
        node = self._get(name)
        deadline = time.monotonic() + timeout
        while True:
            for other in self.nodes.values():
                if other is not node and self._is_failure(other):
                    raise NodeFailed(other.name, other.returncode, other.log_path, other.tail(),
                                     f"failed while waiting for '{name}'")
            rc = node.popen.poll()
            if rc is not None:
                if rc != 0 and not node.stopping:
                    raise NodeFailed(name, rc, node.log_path, node.tail())
                return rc
            if time.monotonic() > deadline:
                raise GraphError(f"node '{name}' still running after {timeout:.1f} s; log {node.log_path}\n"
                                 f"--- last lines ---\n{node.tail()}")
            time.sleep(poll)

    def wait_for_output(self, name: str, pattern: str, timeout: float, poll: float = 0.02) -> re.Match:
        """Wait until the log of ``name`` matches the regular expression ``pattern`` (readiness).

        Raises :class:`NodeFailed` if that node exits first or another node fails,
        :class:`GraphError` on timeout.
        """
        node = self._get(name)
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            m = rx.search(node.output())
            if m:
                return m
            for other in self.nodes.values():
                if self._is_failure(other) or (other is node and not node.running()):
                    raise NodeFailed(other.name, other.returncode, other.log_path, other.tail(),
                                     f"exited before '{name}' printed /{pattern}/")
            if time.monotonic() > deadline:
                raise GraphError(f"node '{name}' did not print /{pattern}/ within {timeout:.1f} s; "
                                 f"log {node.log_path}\n--- last lines ---\n{node.tail()}")
            time.sleep(poll)

    # -- stopping --------------------------------------------------------------------------
    def signal(self, name: str, sig: int) -> None:
        """Send ``sig`` to the node's process group (e.g. SIGKILL to simulate a crash).

        The node is not marked as stopped: a non-zero exit after this still counts as a failure
        unless :meth:`forget_failure` is called (tests that kill a node on purpose do so). A SIGINT sent
        here counts as the graph's one SIGINT: :meth:`stop` does not send another.
        """
        node = self._get(name)
        if node.running():
            if sig == signal.SIGINT:
                self._interrupt(node)
                return
            try:
                os.killpg(node.pid, sig)
            except ProcessLookupError:
                pass

    def forget_failure(self, name: str) -> None:
        """Do not count the exit of ``name`` as a failure (it was killed on purpose)."""
        self._get(name).stopping = True

    def _interrupt(self, node: NodeProcess) -> None:
        """The node's one SIGINT (docs/nodes.md, "Stopping a node"): a second one would land in a shutdown
        already under way — the nodes ignore it, other programs may not — so it is never sent."""
        if node.sigint_at is not None or not node.running():
            return
        if node.stop_handler:
            # in its first instants (the interpreter's start, before the node module's first import) a node still
            # has Python's default handler: a SIGINT then raises KeyboardInterrupt in the start-up code. Its stop
            # handler catches SIGTERM, which Python alone never does: wait (bounded) until /proc shows it
            deadline = time.monotonic() + self.stop_timeout
            while node.running() and not _catches_sigterm(node.pid) and time.monotonic() < deadline:
                time.sleep(0.002)
        node.sigint_at = time.monotonic()
        try:
            os.killpg(node.pid, signal.SIGINT)
        except ProcessLookupError:
            pass

    def _escalate(self, node: NodeProcess, sig: int, waited: float) -> None:
        """SIGTERM / SIGKILL to a node still running ``waited`` s after its SIGINT (or SIGTERM): recorded in
        ``node.escalations`` and said on stderr — a node that needs it did not keep its shutdown contract."""
        name = signal.Signals(sig).name
        node.escalations.append(name)
        print(f"graph: node '{node.name}' (pid {node.pid}) still running {waited:.1f} s after "
              f"{'SIGINT' if sig == signal.SIGTERM else 'SIGTERM'}: {name}; log {node.log_path}",
              file=sys.stderr, flush=True)
        try:
            os.killpg(node.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, name: str, timeout: float | None = None) -> int:
        """Stop the node: one SIGINT (none if the graph sent it already, e.g. :meth:`stop_all`), then — still
        running ``timeout`` s after that SIGINT — SIGTERM, and ``timeout`` s later SIGKILL (each escalation in
        ``node.escalations`` and on stderr); return its exit code."""
        node = self._get(name)
        node.stopping = True
        timeout = self.stop_timeout if timeout is None else timeout
        self._interrupt(node)
        t0 = node.sigint_at if node.sigint_at is not None else time.monotonic()
        for sig, wait_s in ((signal.SIGTERM, timeout), (signal.SIGKILL, timeout), (None, 10.0)):
            remaining = t0 + wait_s - time.monotonic()
            try:
                node.popen.wait(max(0.0, remaining))
                break
            except subprocess.TimeoutExpired:
                if sig is None:
                    break
                self._escalate(node, sig, time.monotonic() - t0)
                t0 = time.monotonic()
        rc = node.popen.wait()
        # reap anything left in the group (children of the node)
        try:
            os.killpg(node.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self._tell_reaper(f"-{node.pid}")
        if node._log_fh is not None:
            node._log_fh.close()
            node._log_fh = None
        return rc

    def stop_all(self, timeout: float | None = None) -> dict[str, int]:
        """Stop every node: SIGINT to all first (so they shut down in parallel), then :meth:`stop` each —
        which sends no second SIGINT and escalates only after ``timeout``."""
        for node in self.nodes.values():
            if node.running():
                node.stopping = True
                self._interrupt(node)
        codes = {}
        for name in list(self.nodes):
            try:
                codes[name] = self.stop(name, timeout)
            except KeyboardInterrupt:  # a second Ctrl-C: kill at once
                for node in self.nodes.values():
                    if node.running():
                        try:
                            os.killpg(node.pid, signal.SIGKILL)
                        except ProcessLookupError:
                            pass
                raise
        return codes

    def summary(self) -> str:
        """One line per node: name, pid, state, log."""
        rows = []
        for n in self.nodes.values():
            state = "running" if n.running() else f"exit {n.returncode}"
            rows.append(f"{n.name:<20} pid {n.pid:<7} {state:<10} {n.log_path}")
        return "\n".join(rows)
