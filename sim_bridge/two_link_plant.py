"""The paper's 2-DOF plant (Sec. 5.1), integrated with RK4 sub-steps under a zero-order-hold torque.

The plant is ``M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + ξ`` with the model of
:class:`adbsmc_ros.core.models.TwoLinkModel` (optionally a :class:`ScaledModel` of it: the paper's
model uncertainty). Over each control period ``control_dt`` the torque ``tau`` (command plus any
time-only disturbance, both held) is constant, and a state-dependent disturbance ``w(q, q̇)`` (the
paper's w(q)) is evaluated at every RK4 stage, so it acts continuously. ``n_substeps`` RK4 steps
make one period.

Two code paths give the same numbers (tested): a scalar fast path for 2-DOF models that provide
``fd2`` and a general numpy path through ``model.forward_dynamics``. The scalar path has a compiled
twin (``compiled``; ``sim_bridge/_plant_kernels.c``, docs/speed.md) for the paper's arm (a
:class:`TwoLinkModel`, possibly scaled) with no disturbance or a :class:`PaperStateDisturbance`; the
scalar Python stays its reference (test/unit/core/test_compiled.py).
"""
from __future__ import annotations

import math

import numpy as np

from adbsmc_ros.core import compiled as _compiled
from adbsmc_ros.core.models import RobotModel, ScaledModel, TwoLinkModel

__all__ = ["TwoDofPlant", "SimulationDiverged", "PaperStateDisturbance"]

#: the rk4 kernel's constants, in the order of sim_bridge/csrc/twolink_rk4.h: the plant's arm
#: (TwoLinkModel.kernel_terms("fd2"), TWO_LINK_CONSTANTS) and its scale × the model
PLANT_CONSTANTS = (("arm", 8), ("scale", 1))
#: the state disturbance's (PaperStateDisturbance.kernel_terms): w acts, with friction, k, b, f_c, v0
PAPER_W_CONSTANTS = (("has_w", 1), ("friction", 1), ("k", 1), ("b", 1), ("fc", 1), ("v0", 1))


class PaperStateDisturbance:
    """The state-dependent torque of the paper's Case One with optional joint friction:
    ``w(q, q̇) = [k cos q1 + k cos(q1+q2), k cos(q1+q2)] − b q̇ − f_c tanh(q̇ / v0)`` [N·m], k = 2 g · scale
    (:class:`adbsmc_ros.core.disturbances.PaperW`); a plain callable that the compiled plant can also
    read (``friction`` False: the first term only)."""

    def __init__(self, k: float, b: float = 0.0, fc: float = 0.0, v0: float = 1.0, friction: bool = False):
        self.k, self.b, self.fc, self.v0, self.friction = float(k), float(b), float(fc), float(v0), bool(friction)
        if self.friction and not self.v0 > 0.0:
            raise ValueError(f"friction smoothing v0 must be > 0, got {v0}")
        self._terms = _compiled.pack(PAPER_W_CONSTANTS, 0, has_w=1.0, friction=float(self.friction), k=self.k, b=self.b,
                                     fc=self.fc, v0=self.v0)

    def __call__(self, q, dq):
        c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
        k = self.k
        w = np.array([k * c1 + k * c12, k * c12])
        if not self.friction:
            return w
        dq = np.asarray(dq, dtype=float)
        return w - self.b * dq - self.fc * np.tanh(dq / self.v0)

    def kernel_terms(self) -> np.ndarray:
        """What the rk4 kernel reads (PAPER_W_CONSTANTS)."""
        return self._terms


class SimulationDiverged(RuntimeError):
    """The integrated state became non-finite or left its sane bounds."""


class TwoDofPlant:
    """RK4 plant for a :class:`RobotModel` (the paper's 2-DOF arm)."""

    def __init__(self, model: RobotModel, control_dt: float = 0.001, n_substeps: int = 4,
                 max_speed: float = 1e3, fast: bool = True):
        if not control_dt > 0:
            raise ValueError(f"control_dt must be > 0, got {control_dt}")
        if int(n_substeps) != n_substeps or n_substeps < 1:
            raise ValueError(f"n_substeps must be an integer >= 1, got {n_substeps}")
        self.model = model
        self.n = model.n
        self.control_dt = float(control_dt)
        self.n_substeps = int(n_substeps)
        self.physics_dt = self.control_dt / self.n_substeps
        self.max_speed = float(max_speed)
        self.fast = bool(fast) and self.n == 2 and hasattr(model, "fd2")
        self._P = self._two_link_terms(model) if self.fast else None
        self._kern = _compiled.load("sim_bridge._plant_kernels") if self._P is not None else None
        self.compiled = self._kern is not None
        self._no_w = _compiled.pack(PAPER_W_CONSTANTS, 0, has_w=0.0, friction=0.0, k=0.0, b=0.0, fc=0.0, v0=0.0)
        self.reset(np.zeros(self.n), np.zeros(self.n))

    @staticmethod
    def _two_link_terms(model):
        """The rk4 kernel's PLANT_CONSTANTS (the arm as TwoLinkModel.fd2 computes it, the scale) when ``model``
        is a TwoLinkModel scaled 0 or more times, else None."""
        scale = 1.0
        while isinstance(model, ScaledModel):
            scale *= model.factor
            model = model.base
        if type(model) is not TwoLinkModel:
            return None
        return _compiled.pack(PLANT_CONSTANTS, 0, arm=model.kernel_terms("fd2"), scale=scale)

    def reset(self, q0, dq0, t0: float = 0.0) -> None:
        self.q = np.array(q0, dtype=float)
        self.dq = np.array(dq0, dtype=float)
        self.t0 = float(t0)
        self.t = float(t0)
        self.k = 0

    def step(self, tau, w=None) -> None:
        """Advance one control period with ``tau`` [N·m] held; ``w(q, dq) -> ξ`` evaluated per stage, or None."""
        tau = np.asarray(tau, dtype=float)
        if self.compiled and (w is None or type(w) is PaperStateDisturbance) and tau.shape == (2,):
            q, dq = np.empty(2), np.empty(2)
            code = self._kern.rk4(self.q, self.dq, np.ascontiguousarray(tau), self._P,
                                  self._no_w if w is None else w.kernel_terms(), self.physics_dt, self.n_substeps,
                                  self.max_speed, q, dq)
            if code == 1:
                self.k += 1
                self.q, self.dq = q, dq
                self.t = self.t0 + self.k * self.control_dt
                return
            if code == 0:
                raise SimulationDiverged(f"2-DOF plant diverged at t={self.t:.4f} s (|dq| > {self.max_speed} rad/s "
                                         f"or not finite)")
        if tau.shape != (self.n,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"plant torque must be {self.n} finite values, got {tau}")
        try:
            with np.errstate(over="raise", invalid="raise", divide="raise"):
                q, dq = self._rk4_fast(tau, w) if self.fast else self._rk4_general(tau, w)
        except (ValueError, OverflowError, FloatingPointError, np.linalg.LinAlgError) as exc:
            raise SimulationDiverged(f"2-DOF plant diverged at t={self.t:.4f} s ({exc})") from None
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))) or np.max(np.abs(dq)) > self.max_speed:
            raise SimulationDiverged(f"2-DOF plant diverged at t={self.t:.4f} s: q={q}, dq={dq}")
        self.k += 1
        self.q, self.dq = q, dq
        self.t = self.t0 + self.k * self.control_dt  # no drift from summing h

    def _rk4_general(self, tau, w):
        fd = self.model.forward_dynamics
        h = self.physics_dt

        def f(q, dq):
            return dq, fd(q, dq, tau + (w(q, dq) if w is not None else 0.0))

        q, dq = self.q, self.dq
        for _ in range(self.n_substeps):
            k1q, k1v = f(q, dq)
            k2q, k2v = f(q + h / 2 * k1q, dq + h / 2 * k1v)
            k3q, k3v = f(q + h / 2 * k2q, dq + h / 2 * k2v)
            k4q, k4v = f(q + h * k3q, dq + h * k3v)
            q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            dq = dq + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            if np.max(np.abs(dq)) > self.max_speed:
                raise FloatingPointError(f"|dq| > {self.max_speed} rad/s")
        return q, dq

    def _rk4_fast(self, tau, w):
        fd2 = self.model.fd2
        h = self.physics_dt
        t1, t2 = float(tau[0]), float(tau[1])

        def f(q1, q2, v1, v2):
            if w is not None:
                x = w((q1, q2), (v1, v2))
                return fd2(q1, q2, v1, v2, t1 + x[0], t2 + x[1])
            return fd2(q1, q2, v1, v2, t1, t2)

        q1, q2 = float(self.q[0]), float(self.q[1])
        v1, v2 = float(self.dq[0]), float(self.dq[1])
        for _ in range(self.n_substeps):
            a1, a2 = f(q1, q2, v1, v2)
            b1, b2 = f(q1 + h / 2 * v1, q2 + h / 2 * v2, v1 + h / 2 * a1, v2 + h / 2 * a2)
            vb1, vb2 = v1 + h / 2 * a1, v2 + h / 2 * a2
            c1, c2 = f(q1 + h / 2 * vb1, q2 + h / 2 * vb2, v1 + h / 2 * b1, v2 + h / 2 * b2)
            vc1, vc2 = v1 + h / 2 * b1, v2 + h / 2 * b2
            vd1, vd2 = v1 + h * c1, v2 + h * c2
            d1, d2 = f(q1 + h * vc1, q2 + h * vc2, vd1, vd2)
            q1 += h / 6 * (v1 + 2 * vb1 + 2 * vc1 + vd1)
            q2 += h / 6 * (v2 + 2 * vb2 + 2 * vc2 + vd2)
            v1 += h / 6 * (a1 + 2 * b1 + 2 * c1 + d1)
            v2 += h / 6 * (a2 + 2 * b2 + 2 * c2 + d2)
            if not (abs(v1) <= self.max_speed and abs(v2) <= self.max_speed):
                raise FloatingPointError(f"|dq| > {self.max_speed} rad/s")
        return np.array([q1, q2]), np.array([v1, v2])
