r"""Smooth start and torque-rate guard on the controller side (no ROS): what reaches FCI is safe.

.. math::
    \tau_{out,0} = 0,\qquad
    \tau_{out,k} = \tau_{out,k-1} + \mathrm{clip}(\mathrm{clip}(\tau_k, \pm\tau_{max}) - \tau_{out,k-1},
        \pm\dot\tau_{max} \Delta t)

FCI wants the first torque 0 and every step within τ̇_max = 1000 N·m/s; on a real Franka this guard is
the user's (libfranka's ``limit_rate`` is off since 0.10), so it sits between the law and the command
(``rate_max`` 900 N·m/s by default, Δt = ``control_dt``, ``tau_max`` per joint). A command that is
None, of the wrong size or not finite never goes out: the last output is held (counted in
``nonfinite``); :meth:`SmoothStart.ramp_down` steps towards zero at the rate bound. State in
:class:`SmoothStartState`; a compiled running cycle held to this code by test/unit/core/test_compiled.py.
docs/safety.md.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core import compiled as _compiled
from adbsmc_ros.core.franka_limits import FCI_TAU_RATE_MAX, FRANKA_TAU_MAX

__all__ = ["SmoothStart", "SmoothStartState", "FCI_TAU_RATE_MAX", "PANDA_TAU_MAX"]

PANDA_TAU_MAX = FRANKA_TAU_MAX  # N·m, FCI's recommended torque bound (FCI.md)


@dataclass
class SmoothStartState:
    """``tau`` is the last output [N·m]; counters of cycles clipped, held (bad input) and emitted."""

    tau: np.ndarray
    started: bool = False
    cycles: int = 0
    clipped: int = 0
    nonfinite: int = 0
    limited: int = 0  # cycles whose output hit the absolute bound tau_max

    def copy(self) -> "SmoothStartState":
        return copy.deepcopy(self)


class SmoothStart:
    """First output exactly zero, then the torque rate clipped to ``rate_max`` [N·m/s] per joint.

    ``filter(tau) -> (tau_out, flags)``: ``flags`` is a dict with ``clipped`` (this cycle's step was
    rate-limited) and ``held`` (the input was None / wrong size / non-finite and the last output was
    held). The output is always finite and of shape (n,).
    """

    def __init__(self, n: int = 7, control_dt: float = 0.001, rate_max: float = 0.9 * FCI_TAU_RATE_MAX,
                 tau_max=None):
        if not (isinstance(n, int) and n > 0):
            raise ValueError(f"SmoothStart n must be a positive int, got {n!r}")
        if not (np.isfinite(control_dt) and control_dt > 0.0):
            raise ValueError(f"SmoothStart control_dt must be finite and > 0, got {control_dt!r}")
        if not (np.isfinite(rate_max) and rate_max > 0.0):
            raise ValueError(f"SmoothStart rate_max must be finite and > 0, got {rate_max!r}")
        self.n = n
        self.control_dt = float(control_dt)
        self.rate_max = float(rate_max)
        self.max_step = self.rate_max * self.control_dt  # N·m per cycle
        if tau_max is None:
            self.tau_max = None
        else:
            self.tau_max = np.broadcast_to(np.asarray(tau_max, dtype=float), (n,)).copy()
            if not (np.all(np.isfinite(self.tau_max)) and np.all(self.tau_max > 0.0)):
                raise ValueError(f"SmoothStart tau_max must be finite and > 0, got {tau_max!r}")
        self.state = SmoothStartState(np.zeros(n))
        self._a, self._abs = np.zeros(n), np.zeros(n)
        self._mask = np.zeros(n, dtype=bool)
        self._neg_tau_max = None if self.tau_max is None else -self.tau_max
        self._kern = _compiled.load("adbsmc_ros.core._kernels")
        self.compiled = self._kern is not None

    def reset(self) -> None:
        """Back to the start: the next output is exactly zero."""
        self.state = SmoothStartState(np.zeros(self.n))

    def _valid(self, tau):
        """The command as a float array of shape (n,) in a work buffer, or None (None, wrong size,
        not numbers, not finite)."""
        if tau is None:
            return None
        try:
            a = np.asarray(tau, dtype=float)
        except (TypeError, ValueError):
            return None
        if a.shape != (self.n,) or not np.isfinite(a, out=self._mask).all():
            return None
        self._a[:] = a
        return self._a

    def filter(self, tau) -> tuple[np.ndarray, dict]:
        st = self.state
        if self.compiled and st.started:
            code = self._kern.smooth_filter(tau, self._a, st.tau, self.tau_max, self.max_step)
            if code >= 0:
                st.cycles += 1
                if code & 1:
                    st.limited += 1
                clipped = code >= 2
                if clipped:
                    st.clipped += 1
                return st.tau.copy(), {"clipped": clipped, "held": False}
            if code == -2:  # n values, not all finite: held
                st.cycles += 1
                st.nonfinite += 1
                return st.tau.copy(), {"clipped": False, "held": True}
            # not n float64 values: the numpy path converts it or holds
        st.cycles += 1
        a = self._valid(tau)
        if a is None:
            st.nonfinite += 1
            return st.tau.copy(), {"clipped": False, "held": True}
        if not st.started:  # the first command is exactly zero (FCI's initial condition)
            st.started = True
            st.tau[:] = 0.0
            clipped = bool(a.any())
            if clipped:
                st.clipped += 1
            return st.tau.copy(), {"clipped": clipped, "held": False}
        b, mask = self._abs, self._mask
        if self.tau_max is not None:  # the absolute bound first: the rate clip then approaches it smoothly
            np.abs(a, out=b)
            if np.greater(b, self.tau_max, out=mask).any():
                st.limited += 1
                np.maximum(a, self._neg_tau_max, out=a)
                np.minimum(a, self.tau_max, out=a)
        delta = np.subtract(a, st.tau, out=a)
        np.abs(delta, out=b)
        clipped = bool(np.greater(b, self.max_step, out=mask).any())
        if clipped:
            st.clipped += 1
            np.clip(delta, -self.max_step, self.max_step, out=delta)
        st.tau += delta
        return st.tau.copy(), {"clipped": clipped, "held": False}

    __call__ = filter

    def ramp_down(self) -> np.ndarray:
        """One cycle towards zero at the rate bound (for a failing law, a stalled state stream or
        shutdown): a ros2_control forward controller holds the last command forever, so "stop" must be
        an explicit ramp to 0, never a held torque or a jump. Counts as a held cycle."""
        st = self.state
        st.cycles += 1
        st.nonfinite += 1
        st.tau -= np.clip(st.tau, -self.max_step, self.max_step)
        return st.tau.copy()
