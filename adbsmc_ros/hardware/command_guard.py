"""What may be written to a real robot this cycle (:class:`CommandGuard`): the latest valid command,
clipped to τ_max, rate limited against τ_J_d, ramped to 0 after ``command_timeout`` or on shutdown.
No robot, no ROS: its rules are unit tests. docs/hardware.md.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
import numpy as np
from adbsmc_ros.core.params import ParameterError


#: N·m/s: 95 % of FCI's τ̇ bound (1000 N·m/s) — the guard's rate limit on every written torque
DEFAULT_RATE = 950.0


@dataclass
class GuardCounters:
    received: int = 0
    accepted: int = 0
    nonfinite: int = 0
    wrong_size: int = 0
    timeouts: int = 0          # times the command timeout started a ramp
    timeout_cycles: int = 0    # cycles written while timed out (ramping or holding 0)
    rate_limited: int = 0      # cycles where the rate bound changed the torque
    clipped: int = 0           # cycles where τ_max changed the torque
    shutdown_cycles: int = 0


class CommandGuard:
    """What may be written to the robot this cycle: the latest valid command, made safe.

    ``offer(values, now)`` takes a command (a sequence of floats) received at robot time ``now`` [s]:
    accepted when it has ``n`` finite values, else rejected and counted. ``torque(now)`` returns the
    torque to write in the cycle at ``now``: the target is the latest accepted command, or 0 when none
    came for ``command_timeout`` (or none since :meth:`restart`, or during :meth:`shutdown`), clipped
    to ``tau_max`` and moved towards the target by at most ``rate_max · dt`` per call (|Δτ| ≤ 1 N·m per
    1 ms cycle at FCI's 1000 N·m/s). The clock is injected (``now``), so timing rules are unit tests.
    """

    def __init__(self, n: int, dt: float, rate_max: float, tau_max, command_timeout: float):
        self.n = int(n)
        self.dt = float(dt)
        self.rate_max = float(rate_max)
        self.step_max = self.rate_max * self.dt
        self.tau_max = np.asarray(tau_max, dtype=float)
        if self.tau_max.shape != (self.n,) or not np.all(self.tau_max > 0):
            raise ParameterError(f"tau_max must be {self.n} values > 0, got {self.tau_max.tolist()}")
        self.command_timeout = float(command_timeout)
        self.counters = GuardCounters()
        self._cmd = np.zeros(self.n)
        self._have_cmd = False
        self._t_cmd = -np.inf
        self.tau = np.zeros(self.n)  # last torque returned
        self.timed_out = False
        self.shutting_down = False
        self._fresh = True
        self._lock = threading.Lock()

    def offer(self, values, now: float) -> bool:
        """A command received at robot time ``now``; True when accepted."""
        c = self.counters
        c.received += 1
        a = np.asarray(values, dtype=float).reshape(-1) if len(values) else np.zeros(0)
        if a.size != self.n:
            c.wrong_size += 1
            return False
        if not np.all(np.isfinite(a)):
            c.nonfinite += 1
            return False
        with self._lock:
            self._cmd[:] = a
            self._have_cmd = True
            self._t_cmd = float(now)
        c.accepted += 1
        return True

    def restart(self) -> None:
        """Torque control (re)started: the first torque is 0 and only a new command counts."""
        with self._lock:
            self._have_cmd = False
            self._t_cmd = -np.inf
        self.tau[:] = 0.0
        self.timed_out = False
        self._fresh = True

    def shutdown(self) -> None:
        """From now on the target is 0 (the loop ends once :attr:`at_zero`)."""
        self.shutting_down = True

    @property
    def at_zero(self) -> bool:
        return not np.any(self.tau)

    def torque(self, now: float, applied=None) -> np.ndarray:
        """The torque for the cycle at robot time ``now``. ``applied``: the last torque the robot
        reports having received (libfranka's ``tau_J_d``); the rate bound is taken from it, as
        libfranka's own ``limitRate`` does, so that two writes landing in one robot cycle (a client
        catching up) still change the robot's torque by at most one step."""
        c = self.counters
        if self._fresh:  # the first torque after (re)starting torque control is 0 (FCI's rule)
            self._fresh = False
            self.tau[:] = 0.0
            return self.tau
        if applied is not None:
            a = np.asarray(applied, dtype=float)
            if a.shape == (self.n,) and np.all(np.isfinite(a)):
                self.tau = a.copy()
        with self._lock:
            have, t_cmd = self._have_cmd, self._t_cmd
            target = self._cmd.copy()
        stale = have and (now - t_cmd) > self.command_timeout
        if stale and not self.timed_out:
            c.timeouts += 1
        self.timed_out = bool(stale)
        if self.shutting_down or not have or stale:
            target[:] = 0.0
            if self.shutting_down:
                c.shutdown_cycles += 1
            elif stale:
                c.timeout_cycles += 1
        clipped = np.clip(target, -self.tau_max, self.tau_max)
        if np.any(clipped != target):
            c.clipped += 1
        delta = clipped - self.tau
        limited = np.clip(delta, -self.step_max, self.step_max)
        if np.any(limited != delta):
            c.rate_limited += 1
        self.tau = self.tau + limited
        # a value that would be non-finite cannot arise (finite inputs only); checked anyway
        if not np.all(np.isfinite(self.tau)):  # pragma: no cover - defensive
            self.tau[:] = 0.0
        return self.tau
