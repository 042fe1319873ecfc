"""Adaptive integral sliding-mode control (reconstructed standard form; docs/baselines.md).
"""
from __future__ import annotations

from dataclasses import dataclass
import numpy as np
from adbsmc_ros.core import compiled
from adbsmc_ros.core.params import PER_JOINT, Param, Schema
from adbsmc_ros.core.controllers.base import Controller, ControllerState, _sat, per_joint


AISMC_SCHEMA = Schema(
    "aismc",
    (
        Param("K_D", float, [10.0, 10.0], "1/s", "derivative gain of the integral surface", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("K_P", float, [25.0, 25.0], "1/s²", "proportional gain of the integral surface", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("c", float, [10.0, 5.0], "1/s", "linear reaching gain (shared with ADBSMC's c)", lo=0.0, size=PER_JOINT),
        Param("phi", float, 0.01, "rad/s", "boundary layer φ (shared with ADBSMC's δ)", lo=0.0, lo_open=True),
        Param("gamma", float, [200.0, 200.0], "1/rad", "adaptation rate: dK̂/dt = γ |s| outside the dead zone", lo=0.0, size=PER_JOINT),
        Param("sigma", float, 0.0, "1/s", "leakage σ of the adaptive gain (0 = none)", lo=0.0),
        Param("dead_zone", float, 0.001, "rad/s", "no adaptation while |s| is below this", lo=0.0),
        Param("K0", float, [1.0, 1.0], "rad/s²", "initial switching gain K̂(0)", lo=0.0, size=PER_JOINT),
        Param("K_max", float, 500.0, "rad/s²", "upper bound of the adaptive gain (projection)", lo=0.0, lo_open=True),
    ),
)


#: the ``aismc_law`` kernel's constants, in the order of AISMC_CONSTS (adbsmc_ros/core/csrc/law_aismc.h)
AISMC_CONSTANTS = (("K_D", "n"), ("K_P", "n"), ("c", "n"), ("gamma", "n"), ("phi", 1), ("sigma", 1), ("dead_zone", 1),
                   ("K_max", 1))


@dataclass
class AISMCState(ControllerState):
    integral: np.ndarray | None = None  # ∫ e dt [rad·s]
    s0: np.ndarray | None = None        # ė(0) + K_D e(0)
    K_hat: np.ndarray | None = None


class AISMC(Controller):
    """Adaptive integral SMC (reconstructed; cf. Baek, Jin, Han, IEEE TIE 2016).

    .. math::
        s = \\dot e + K_D e + K_P \\int e\\,dt - (\\dot e(0) + K_D e(0)),\\qquad
        \\tau = M(\\ddot q_d - K_D \\dot e - K_P e - c\\,s - \\hat K \\odot \\mathrm{sat}(s/\\varphi)) + C\\dot q + G

        \\dot{\\hat K}_i = \\gamma_i |s_i| - \\sigma \\hat K_i \\text{ (outside the dead zone)}

    The integral surface starts at s(0) = 0 (no reaching phase).
    """

    name = "aismc"
    schema = AISMC_SCHEMA
    reconstructed = True

    def _initial_state(self):
        return AISMCState(K_hat=np.array(self.params.K0, float), integral=np.zeros(self.n))

    def __init__(self, model, params=None, robot_adds_gravity=False):
        super().__init__(model, params, robot_adds_gravity)
        self._diag = {"s": np.zeros(self.n), "K_hat": np.zeros(self.n)}
        self._init_compiled()

    def _compiled_setup(self):
        p, n = self.params, self.n
        self._consts = compiled.pack(
            AISMC_CONSTANTS, n, K_D=per_joint(p.K_D, n), K_P=per_joint(p.K_P, n), c=per_joint(p.c, n),
            gamma=per_joint(p.gamma, n), phi=float(p.phi), sigma=float(p.sigma), dead_zone=float(p.dead_zone),
            K_max=float(p.K_max))
        self._tau_full = np.zeros(n)

    def _law_compiled(self, t, dt, M, nle, G, out, tau_last):
        st = self.state
        first = st.s0 is None
        if first:
            st.s0 = np.zeros(self.n)
        if st.K_hat.dtype != np.float64 or st.integral.dtype != np.float64:  # pragma: no cover - set by hand
            st.K_hat, st.integral = np.asarray(st.K_hat, float), np.asarray(st.integral, float)
        d = self._diag
        return self._kern.aismc_law(self._X, self._E_flat, M, nle, G, self._consts, st.integral, st.s0, st.K_hat, d["s"],
                                    d["K_hat"], self._tau_full, out, tau_last, dt, first, self.robot_adds_gravity)

    def _law(self, t, dt, M, nle, G):
        p, st = self.params, self.state
        e, de = self._e, self._de
        if st.s0 is None:
            st.s0 = de + p.K_D * e
        st.integral = st.integral + e * dt  # right rectangle rule (the current e over the last period), O(dt)
        s = de + p.K_D * e + p.K_P * st.integral - st.s0
        if dt > 0.0:
            abs_s = np.abs(s)
            rate = p.gamma * abs_s
            rate[abs_s <= p.dead_zone] = 0.0  # no adaptation inside the dead zone
            rate -= p.sigma * st.K_hat
            st.K_hat = np.minimum(np.maximum(st.K_hat + dt * rate, 0.0), p.K_max)
        v = self._ddq_d - p.K_D * de - p.K_P * e - p.c * s - st.K_hat * _sat(s / p.phi)
        tau = M.dot(v)
        tau += nle
        d = self._diag
        d["s"][:] = s
        d["K_hat"][:] = st.K_hat
        return tau, d
