"""Conventional sliding-mode control (reconstructed standard form; docs/baselines.md).
"""
from __future__ import annotations

import numpy as np
from adbsmc_ros.core.params import PER_JOINT, Param, Schema
from adbsmc_ros.core.controllers.base import Controller, _sat


SMC_SCHEMA = Schema(
    "smc",
    (
        Param("lam", float, [5.0, 5.0], "1/s", "surface slope Λ: s = ė + Λ e", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("c", float, [10.0, 5.0], "1/s", "linear reaching gain (shared with ADBSMC's c)", lo=0.0, size=PER_JOINT),
        Param("K", float, [20.0, 20.0], "rad/s²", "switching gain K", lo=0.0, size=PER_JOINT),
        Param("phi", float, 0.01, "rad/s", "boundary layer φ of sat(s/φ) (shared with ADBSMC's δ)", lo=0.0, lo_open=True),
    ),
)


class SMC(Controller):
    """Classical SMC with a boundary layer (reconstructed standard form).

    .. math::
        s = \\dot e + \\Lambda e,\\qquad
        \\tau = M(\\ddot q_d - \\Lambda \\dot e - c\\,s - K\\,\\mathrm{sat}(s/\\varphi)) + C\\dot q + G
    """

    name = "smc"
    schema = SMC_SCHEMA
    reconstructed = True

    def __init__(self, model, params=None, robot_adds_gravity=False):
        super().__init__(model, params, robot_adds_gravity)
        self._diag = {"s": np.zeros(self.n)}

    def _law(self, t, dt, M, nle, G):
        p = self.params
        e, de = self._e, self._de
        s = self._diag["s"]
        np.multiply(p.lam, e, out=s)
        s += de
        v = self._ddq_d - p.lam * de - p.c * s - p.K * _sat(s / p.phi)
        tau = M.dot(v)
        tau += nle
        return tau, self._diag
