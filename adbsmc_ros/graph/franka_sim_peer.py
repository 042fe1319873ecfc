"""franka-sim as a test peer of ``fci_bridge``: started and stopped by PID, loopback only.

franka-sim (a MuJoCo FR3 behind the libfranka network protocol) lives in ``.venv-franka-sim`` (``make
franka-sim``) with the offline FR3 model built by ``tools/franka_sim_server.py``. libfranka always uses
TCP port 1337, so the server runs in its own network namespace (``unshare --net``, loopback only): every
test gets a private 127.0.0.1:1337, and every process that talks to it is started inside with
:attr:`FrankaSimPeer.netns_prefix` (``nsenter``, which execs in place). Without namespaces (not root)
it falls back to the host's loopback under an ``flock``, so two test runs never share a server.
docs/hardware.md, ../shared/reference/FCI_PEER.md.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

__all__ = ["nice_prefix", "FrankaSimPeer", "FrankaSimUnavailable", "repo_root", "franka_sim_python", "fr3_mjcf_path"]

PORT = 1337  # libfranka's fixed FCI port


class FrankaSimUnavailable(RuntimeError):
    """The franka-sim venv or model is missing (``make franka-sim`` sets them up)."""


def repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


def franka_sim_python() -> Path:
    return repo_root() / ".venv-franka-sim" / "bin" / "python"


def fr3_mjcf_path() -> Path:
    return Path(os.environ.get("FR3_MJCF") or repo_root() / ".venv-franka-sim" / "fr3.xml")


def netns_available() -> bool:
    """True when ``unshare --net`` works here (root, or user namespaces allowed)."""
    try:
        return subprocess.run(["unshare", "--net", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def nice_prefix(niceness: int) -> list[str]:
    """``nice -n N`` for a negative N when we may raise priority (root), else nothing."""
    if niceness == 0 or (niceness < 0 and os.geteuid() != 0):
        return []
    return ["nice", "-n", str(int(niceness))]


class FrankaSimPeer:
    """One franka-sim server on 127.0.0.1:1337 (in its own network namespace when possible).

    Parameters
    ----------
    log_path:
        File for the server's output.
    enforce_comm_constraints:
        Sets ``FRANKA_SIM_ENFORCE_COMM_CONSTRAINTS=1``: 20 lost cycles abort the motion with
        ``communication_constraints_violation`` (off: lost cycles are only counted).
    use_netns:
        ``None``: a namespace when :func:`netns_available`, else the host loopback under a lock.
    start_q:
        the arm's start pose: ``home`` (default, the pose config/fr3.yaml's reference starts from),
        7 comma-separated angles, or ``""`` for franka-sim's own (joints 1 and 3 coaxial).
    real_time_factor:
        pace the simulated robot at this fraction of real time (robot time and dynamics unchanged;
        the client gets 1/factor ms of wall time per 1 ms cycle).
    niceness:
        ``nice`` value of the server (negative: more CPU share; needs root, else ignored). The robot's
        side of FCI is a real-time system; on a shared 2-core machine the simulated one needs a
        larger share of the CPU to keep its 1 ms step, as the robot PC's loop gets real-time priority.
    rt_priority:
        SCHED_FIFO priority of the server (``chrt --fifo``; 0: off; root only, else ignored): the
        robot's side of FCI is a real-time system.
    stats_path:
        the server writes the robot side's cycle statistics here when it stops (``serve --stats``:
        cycles, lost, violations, round trip, achieved pace; ``tools/franka_sim_server.py`` PeerStats).
    """

    def __init__(self, log_path: str | os.PathLike, enforce_comm_constraints: bool = False,
                 use_netns: bool | None = None, ready_timeout: float = 30.0, niceness: int = 0,
                 start_q: str = "home", real_time_factor: float = 1.0, stats_path: str | os.PathLike | None = None,
                 rt_priority: int = 0):
        self.log_path = os.fspath(log_path)
        self.enforce_comm_constraints = bool(enforce_comm_constraints)
        self.use_netns = netns_available() if use_netns is None else bool(use_netns)
        self.ready_timeout = float(ready_timeout)
        self.niceness = int(niceness)
        self.start_q = start_q
        self.real_time_factor = float(real_time_factor)
        self.stats_path = None if stats_path is None else os.fspath(stats_path)
        self.rt_priority = int(rt_priority)
        self.popen: subprocess.Popen | None = None
        self._lock_fh = None
        self._log_fh = None

    # -- the namespace -----------------------------------------------------------------------
    @property
    def pid(self) -> int:
        if self.popen is None:
            raise RuntimeError("franka-sim is not running")
        return self.popen.pid

    @property
    def netns_prefix(self) -> list[str]:
        """argv prefix that runs a program in the server's network namespace (empty without one)."""
        if not self.use_netns:
            return []
        return ["nsenter", f"--net=/proc/{self.pid}/ns/net", "--"]

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> FrankaSimPeer:
        py, mjcf = franka_sim_python(), fr3_mjcf_path()
        if not py.exists() or not mjcf.exists():
            raise FrankaSimUnavailable(f"franka-sim venv or model missing ({py}, {mjcf}): run `make franka-sim`")
        fifo = ["chrt", "--fifo", str(self.rt_priority)] if self.rt_priority > 0 and os.geteuid() == 0 else []
        server = [*fifo, *nice_prefix(self.niceness), os.fspath(py), os.fspath(repo_root() / "tools" / "franka_sim_server.py"), "serve",
                  "--host", "127.0.0.1", "--port", str(PORT), "--mjcf", os.fspath(mjcf)]
        if self.start_q:
            server += ["--start-q", self.start_q]
        server += ["--reset-each-session"]  # each test's connection starts at the start pose, at rest
        if self.real_time_factor != 1.0:
            server += ["--real-time-factor", repr(self.real_time_factor)]
        if self.stats_path:
            server += ["--stats", self.stats_path]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("FRANKA_SIM_ENFORCE_COMM_CONSTRAINTS", None)
        if self.enforce_comm_constraints:
            env["FRANKA_SIM_ENFORCE_COMM_CONSTRAINTS"] = "1"
        if self.use_netns:
            # unshare execs sh in the new namespace, sh brings lo up and execs the server: one PID
            argv = ["unshare", "--net", "--", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", *server]
        else:
            self._lock_fh = open(os.path.join(tempfile.gettempdir(), f"adbsmc_ros_franka_sim_{PORT}.lock"), "a+")
            fcntl.flock(self._lock_fh, fcntl.LOCK_EX)  # another run holds the port: wait for it
            argv = server
        self._log_fh = open(self.log_path, "w", encoding="utf-8")
        self.popen = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=self._log_fh,
                                      stderr=subprocess.STDOUT, env=env, start_new_session=True)
        deadline = time.monotonic() + self.ready_timeout
        while "READY" not in self.output():
            if self.popen.poll() is not None or time.monotonic() > deadline:
                tail = self.output()[-3000:]
                self.stop()
                raise RuntimeError(f"franka-sim did not get ready (log {self.log_path}):\n{tail}")
            time.sleep(0.05)
        return self

    def enforce_comm_constraints_now(self, on: bool = True) -> None:
        """Switch franka-sim's 20-lost-cycle abort on (off) for the current session (SIGUSR1/SIGUSR2;
        the next connection goes back to ``enforce_comm_constraints``)."""
        word = f"constraints {'enforced' if on else 'not enforced'}"
        before = self.output().count(word)
        os.kill(self.pid, signal.SIGUSR1 if on else signal.SIGUSR2)
        deadline = time.monotonic() + 10.0
        while self.output().count(word) <= before:
            if time.monotonic() > deadline:
                raise RuntimeError(f"franka-sim did not confirm '{word}' (log {self.log_path})")
            time.sleep(0.01)

    def output(self) -> str:
        try:
            return Path(self.log_path).read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM by PID (the wrapper shuts the server down cleanly), SIGKILL after ``timeout``."""
        rc = None
        if self.popen is not None:
            if self.popen.poll() is None:
                self.popen.send_signal(signal.SIGTERM)
                try:
                    self.popen.wait(timeout)
                except subprocess.TimeoutExpired:
                    self.popen.kill()
                    self.popen.wait()
            rc = self.popen.returncode
        if self._log_fh is not None:
            self._log_fh.close()
            self._log_fh = None
        if self._lock_fh is not None:
            fcntl.flock(self._lock_fh, fcntl.LOCK_UN)
            self._lock_fh.close()
            self._lock_fh = None
        return rc

    def __enter__(self) -> FrankaSimPeer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
