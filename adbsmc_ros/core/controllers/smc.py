"""Conventional sliding-mode control (reconstructed standard form; docs/baselines.md).
"""
from __future__ import annotations

import numpy as np
from adbsmc_ros.core import compiled
from adbsmc_ros.core.params import PER_JOINT, Param, Schema
from adbsmc_ros.core.controllers.base import Controller, _sat, per_joint


SMC_SCHEMA = Schema(
    "smc",
    (
        Param("lam", float, [5.0, 5.0], "1/s", "surface slope Λ: s = ė + Λ e", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("c", float, [10.0, 5.0], "1/s", "linear reaching gain (shared with ADBSMC's c)", lo=0.0, size=PER_JOINT),
        Param("K", float, [20.0, 20.0], "rad/s²", "switching gain K", lo=0.0, size=PER_JOINT),
        Param("phi", float, 0.01, "rad/s", "boundary layer φ of sat(s/φ) (shared with ADBSMC's δ)", lo=0.0, lo_open=True),
    ),
)


#: the ``smc_law`` kernel's constants, in the order of SMC_CONSTS (adbsmc_ros/core/csrc/law_smc.h)
SMC_CONSTANTS = (("lam", "n"), ("c", "n"), ("K", "n"), ("phi", 1))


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
        self._init_compiled()

    def _compiled_setup(self):
        p, n = self.params, self.n
        self._consts = compiled.pack(SMC_CONSTANTS, n, lam=per_joint(p.lam, n), c=per_joint(p.c, n), K=per_joint(p.K, n),
                                     phi=float(p.phi))
        self._tau_full = np.zeros(n)

    def _law_compiled(self, t, dt, M, nle, G, out, tau_last):
        return self._kern.smc_law(self._X, self._E_flat, M, nle, G, self._consts, self._diag["s"], self._tau_full, out,
                                  tau_last, self.robot_adds_gravity)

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
