"""Computed-torque PD: τ = M (q̈_d − K_d ė − K_p e) + C q̇ + G (docs/baselines.md).
"""
from __future__ import annotations

from adbsmc_ros.core.params import PER_JOINT, Param, Schema
from adbsmc_ros.core.controllers.base import Controller


CTPD_SCHEMA = Schema(
    "ctpd",
    (
        Param("Kp", float, [100.0, 100.0], "1/s²", "proportional gain (ω_n²)", lo=0.0, size=PER_JOINT),
        Param("Kd", float, [20.0, 20.0], "1/s", "derivative gain (2 ζ ω_n)", lo=0.0, size=PER_JOINT),
    ),
)


class ComputedTorquePD(Controller):
    """Computed-torque PD: τ = M (q̈_d − K_d ė − K_p e) + C q̇ + G."""

    name = "ctpd"
    schema = CTPD_SCHEMA

    def _law(self, t, dt, M, nle, G):
        p = self.params
        tau = M.dot(self._ddq_d - p.Kd * self._de - p.Kp * self._e)
        tau += nle
        return tau, self._diag
