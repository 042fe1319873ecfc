"""Joint impedance as libfranka's example (damps q̇) and with error damping (damps ė);
docs/baselines.md.
"""
from __future__ import annotations

import numpy as np
from adbsmc_ros.core import compiled
from adbsmc_ros.core.params import PER_JOINT, Param, Schema
from adbsmc_ros.core.controllers.base import Controller, per_joint


IMPEDANCE_SCHEMA = Schema(
    "impedance",
    (
        Param("K", float, [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0], "N·m/rad", "joint stiffness (libfranka example)", lo=0.0, size=PER_JOINT),
        Param("D", float, [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0], "N·m·s/rad", "joint damping (libfranka example)", lo=0.0, size=PER_JOINT),
        Param("damp_relative", bool, False, "", "damp q̇ − q̇_d instead of q̇ (libfranka's example damps q̇)"),
    ),
)


#: the ``impedance_law`` kernel's constants, in the order of IMPEDANCE_CONSTS (adbsmc_ros/core/csrc/law_impedance.h)
IMPEDANCE_CONSTANTS = (("K", "n"), ("D", "n"))


class JointImpedance(Controller):
    """Joint impedance as in libfranka's example: τ = K (q_d − q) − D q̇ + C q̇ (+ G when the robot does not add it).

    With ``damp_relative`` the damping acts on q̇ − q̇_d (a tracking variant; off by default).
    """

    name = "impedance"
    schema = IMPEDANCE_SCHEMA
    _damp_error = None  # the error rate ė instead of q̇ (None: the damp_relative parameter)

    def __init__(self, model, params=None, robot_adds_gravity=False):
        super().__init__(model, params, robot_adds_gravity)
        self._init_compiled()

    def _compiled_setup(self):
        p, n = self.params, self.n
        self._consts = compiled.pack(IMPEDANCE_CONSTANTS, n, K=per_joint(p.K, n), D=per_joint(p.D, n))
        self._tau_full = np.zeros(n)
        damp_error = bool(p.damp_relative) if self._damp_error is None else self._damp_error
        self._dv_row = 2 if damp_error else 1

    def _law_compiled(self, t, dt, M, nle, G, out, tau_last):
        return self._kern.impedance_law(self._X, self._E_flat, self._dv_row, nle, G, self._consts, self._tau_full, out,
                                        tau_last, self.robot_adds_gravity)

    def _law(self, t, dt, M, nle, G):
        p = self.params
        dv = self._de if p.damp_relative else self._dq
        tau = p.K * self._e
        np.negative(tau, out=tau)     # K (q_d − q)
        tau -= p.D * dv
        tau += nle
        return tau, self._diag


IMPEDANCE_ED_SCHEMA = Schema("impedance_ed", IMPEDANCE_SCHEMA.params[:2])


class JointImpedanceErrorDamping(JointImpedance):
    """Joint impedance damping the error rate: τ = K (q_d − q) − D (q̇ − q̇_d) + C q̇ (+ G), libfranka's
    example gains (the same law as ``impedance`` with ``damp_relative``; its own name so that tables
    and campaigns carry both forms side by side)."""

    name = "impedance_ed"
    schema = IMPEDANCE_ED_SCHEMA
    _damp_error = True

    def _law(self, t, dt, M, nle, G):
        p = self.params
        tau = p.K * self._e
        np.negative(tau, out=tau)     # K (q_d − q)
        tau -= p.D * self._de         # − D (q̇ − q̇_d)
        tau += nle
        return tau, self._diag
