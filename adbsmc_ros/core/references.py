"""Reference trajectories: q_d(t), q̇_d(t), q̈_d(t) analytic, in radians and seconds.

* :class:`PaperSinusoid` — the paper's 2-DOF reference (Sec. 5.1):
  q1d = cos(πt/12 + π/2), q2d = sin(πt/12 + π/2); ``table(t)`` gives it at every instant of t at once.
* :class:`JointSinusoid` — smooth joint-space reference for the Panda: q_d = q0 + A ⊙ sin(ω t + φ)
  · r(t), with a C² ramp r(t) (quintic smoothstep over ``ramp`` seconds) so that q_d, q̇_d and q̈_d
  start at q0, 0, 0: the arm starts on the reference at rest and the first torque can be zero.
  Its evaluation has a compiled path (``compiled``; docs/speed.md), bit for bit this numpy code
  (test/unit/core/test_compiled.py).
"""
from __future__ import annotations

import numpy as np

from adbsmc_ros.core import compiled as _compiled
from adbsmc_ros.core.controllers import Reference
from adbsmc_ros.core.params import PER_JOINT, Param, Schema

__all__ = ["PaperSinusoid", "JointSinusoid", "JOINT_SINUSOID_SCHEMA", "smoothstep5"]

#: the sinusoid kernel's constants, in the order of SINUSOID_CONSTS (adbsmc_ros/core/csrc/signals.h)
SINUSOID_CONSTANTS = (("omega", 1), ("q0", "n"), ("A", "n"), ("phi", "n"), ("sin_phi", "n"), ("Aw", "n"),
                      ("neg_Aw2", "n"))


class PaperSinusoid:
    """q_d = [cos(w t + π/2), sin(w t + π/2)], w = π/12 rad/s (paper Sec. 5.1)."""

    n = 2

    def __init__(self, omega: float = np.pi / 12.0):
        self.omega = float(omega)

    def __call__(self, t: float) -> Reference:
        w = self.omega
        ph = w * t + np.pi / 2.0
        c, s = np.cos(ph), np.sin(ph)
        return Reference(np.array([c, s]), np.array([-w * s, w * c]), np.array([-w * w * c, -w * w * s]))

    def table(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, q̇_d, q̈_d), each (len(t), 2), row i those of ``self(t[i])`` (the same element-wise operations)."""
        w = self.omega
        ph = w * np.asarray(t, dtype=float).reshape(-1) + np.pi / 2.0
        c, s = np.cos(ph), np.sin(ph)
        return (np.stack([c, s], axis=1), np.stack([-w * s, w * c], axis=1),
                np.stack([-w * w * c, -w * w * s], axis=1))


def smoothstep5(x):
    """Quintic smoothstep on [0, 1] and its first two derivatives (w.r.t. x)."""
    x = np.clip(x, 0.0, 1.0)
    r = x**3 * (10 - 15 * x + 6 * x**2)
    dr = 30 * x**2 * (1 - x) ** 2
    ddr = 60 * x * (1 - x) * (1 - 2 * x)
    return r, dr, ddr


JOINT_SINUSOID_SCHEMA = Schema(
    "reference",
    (
        Param("q0", float, [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398], "rad", "centre pose (the Panda home pose)", size=PER_JOINT),
        Param("amplitude", float, [0.2, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0], "rad", "sinusoid amplitude per joint", lo=0.0, hi=1.0, size=PER_JOINT),
        Param("period", float, 4.0, "s", "sinusoid period", lo=0.1, hi=1000.0),
        Param("phase", float, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "rad", "phase per joint", size=PER_JOINT),
        Param("ramp", float, 1.0, "s", "C² ramp-in time of the amplitude (0 = none)", lo=0.0, hi=100.0),
    ),
)


class JointSinusoid:
    """q_d = q0 + r(t) A ⊙ (sin(ω t + φ) − sin φ), with a quintic ramp r over ``ramp`` seconds."""

    def __init__(self, params=None, n: int = 7):
        p = JOINT_SINUSOID_SCHEMA.resolve(dict(params or {}), n_joints=n, prefix="reference.")
        self.params = p
        self.n = n
        self.q0, self.A, self.phi, self.ramp = p.q0, p.amplitude, p.phase, p.ramp
        self.omega = 2.0 * np.pi / p.period
        self._sin_phi = np.sin(self.phi)
        self._Aw = self.A * self.omega
        self._neg_Aw2 = -self.A * self.omega * self.omega
        self._kern = _compiled.load("adbsmc_ros.core._kernels")
        self.compiled = self._kern is not None
        per_joint = {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in
                     (("q0", self.q0), ("A", self.A), ("phi", self.phi), ("sin_phi", self._sin_phi), ("Aw", self._Aw),
                      ("neg_Aw2", self._neg_Aw2))}
        self._consts = _compiled.pack(SINUSOID_CONSTANTS, n, omega=float(self.omega), **per_joint)

    def __call__(self, t: float) -> Reference:
        """Reference(q_d, q̇_d, q̈_d) at ``t`` [s], three new arrays. The ramp factors are scalars
        (Python math); after the ramp the result is bit-identical to the general formula with r = 1,
        ṙ = r̈ = 0, so that branch skips the products."""
        if self.compiled:
            t = float(t)
            if self.ramp > 0.0 and t < self.ramp:
                x = min(max(t / self.ramp, 0.0), 1.0)
                r = x ** 3 * (10 - 15 * x + 6 * x ** 2)
                dr = 30 * x ** 2 * (1 - x) ** 2 / self.ramp
                ddr = 60 * x * (1 - x) * (1 - 2 * x) / self.ramp ** 2
                return Reference.of(*self._kern.sinusoid(t, self._consts, True, r, dr, ddr))
            return Reference.of(*self._kern.sinusoid(t, self._consts, False, 0.0, 0.0, 0.0))
        w = self.omega
        arg = w * t + self.phi
        sin_arg = np.sin(arg)
        y = self.A * (sin_arg - self._sin_phi)
        dy = self._Aw * np.cos(arg)
        ddy = self._neg_Aw2 * sin_arg
        if self.ramp > 0.0 and t < self.ramp:
            x = min(max(t / self.ramp, 0.0), 1.0)
            r = x ** 3 * (10 - 15 * x + 6 * x ** 2)
            dr = 30 * x ** 2 * (1 - x) ** 2 / self.ramp
            ddr = 60 * x * (1 - x) * (1 - 2 * x) / self.ramp ** 2
            return Reference(self.q0 + r * y, dr * y + r * dy, ddr * y + 2.0 * dr * dy + r * ddy)
        return Reference(self.q0 + y, dy, ddy)
