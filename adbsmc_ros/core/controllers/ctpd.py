"""Computed-torque PD: τ = M (q̈_d − K_d ė − K_p e) + C q̇ + G (docs/baselines.md).
"""
from __future__ import annotations

import numpy as np
from adbsmc_ros.core import compiled

from adbsmc_ros.core.params import PER_JOINT, Param, Schema
from adbsmc_ros.core.controllers.base import Controller, per_joint


CTPD_SCHEMA = Schema(
    "ctpd",
    (
        Param("Kp", float, [100.0, 100.0], "1/s²", "proportional gain (ω_n²)", lo=0.0, size=PER_JOINT),
        Param("Kd", float, [20.0, 20.0], "1/s", "derivative gain (2 ζ ω_n)", lo=0.0, size=PER_JOINT),
    ),
)


#: the ``ctpd_law`` kernel's constants, in the order of CTPD_CONSTS (adbsmc_ros/core/csrc/law_ctpd.h)
CTPD_CONSTANTS = (("Kp", "n"), ("Kd", "n"))


class ComputedTorquePD(Controller):
    """Computed-torque PD: τ = M (q̈_d − K_d ė − K_p e) + C q̇ + G."""

    name = "ctpd"
    schema = CTPD_SCHEMA

    def __init__(self, model, params=None, robot_adds_gravity=False):
        super().__init__(model, params, robot_adds_gravity)
        self._init_compiled()

    def _compiled_setup(self):
        p, n = self.params, self.n
        self._consts = compiled.pack(CTPD_CONSTANTS, n, Kp=per_joint(p.Kp, n), Kd=per_joint(p.Kd, n))
        self._tau_full = np.zeros(n)

    def _law_compiled(self, t, dt, M, nle, G, out, tau_last):
        return self._kern.ctpd_law(self._X, self._E_flat, M, nle, G, self._consts, self._tau_full, out, tau_last,
                                   self.robot_adds_gravity)

    def _law(self, t, dt, M, nle, G):
        p = self.params
        tau = M.dot(self._ddq_d - p.Kd * self._de - p.Kp * self._e)
        tau += nle
        return tau, self._diag
