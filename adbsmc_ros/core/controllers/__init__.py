"""Joint-space torque controllers behind one interface, and their registry.

    ctrl = make_controller(name, model, params, robot_adds_gravity=...)
    ctrl.reset(t0, q0, dq0)
    tau, diag = ctrl.step(t, q, dq, ref)      # ref: Reference(q_d, dq_d, ddq_d); tau [N·m]

One module per law family (adbsmc, smc, aismc, t2f_sfosmc, impedance, ctpd) over
:class:`~adbsmc_ros.core.controllers.base.Controller`; :data:`CONTROLLERS` is the one list of names
(every other list derives from it). ``diag`` holds the controller's own buffers, rewritten by the next
step: copy what you keep. Convention: plant ``M q̈ + C q̇ + G = τ + ξ``, ``e = q − q_d``.
SMC, AISMC and T2F-SFOSMC are reconstructed standard forms (docs/baselines.md, CONTROL_LAWS.md).
"""
from __future__ import annotations

from adbsmc_ros.core.controllers.adbsmc import ADBSMC, ADBSMC_SCHEMA, ADBSMCState
from adbsmc_ros.core.controllers.aismc import AISMC, AISMC_SCHEMA, AISMCState
from adbsmc_ros.core.controllers.base import Controller, ControllerState, Reference, fal, sat, sig
from adbsmc_ros.core.controllers.ctpd import CTPD_SCHEMA, ComputedTorquePD
from adbsmc_ros.core.controllers.impedance import (
    IMPEDANCE_ED_SCHEMA,
    IMPEDANCE_SCHEMA,
    JointImpedance,
    JointImpedanceErrorDamping,
)
from adbsmc_ros.core.controllers.smc import SMC, SMC_SCHEMA
from adbsmc_ros.core.controllers.t2f_sfosmc import T2F_SCHEMA, T2FSFOSMC, T2FState, gl_weights, it2_fuzzy_gain
from adbsmc_ros.core.models import RobotModel
from adbsmc_ros.core.params import ParameterError, Schema

__all__ = [
    "Reference", "Controller", "ControllerState", "ADBSMC", "ADBSMCState", "SMC", "AISMC", "AISMCState", "T2FSFOSMC",
    "T2FState", "JointImpedance", "JointImpedanceErrorDamping", "ComputedTorquePD", "CONTROLLERS", "LABELS",
    "make_controller", "controller_schema", "fal", "sig", "sat", "gl_weights", "it2_fuzzy_gain",
    "ADBSMC_SCHEMA", "SMC_SCHEMA", "AISMC_SCHEMA", "T2F_SCHEMA", "IMPEDANCE_SCHEMA", "IMPEDANCE_ED_SCHEMA", "CTPD_SCHEMA",
]


CONTROLLERS: dict[str, type[Controller]] = {
    "adbsmc": ADBSMC,
    "smc": SMC,
    "aismc": AISMC,
    "t2f_sfosmc": T2FSFOSMC,
    "impedance": JointImpedance,
    "impedance_ed": JointImpedanceErrorDamping,
    "ctpd": ComputedTorquePD,
}

LABELS = {
    "adbsmc": "ADBSMC",
    "smc": "SMC (reconstructed)",
    "aismc": "AISMC (reconstructed)",
    "t2f_sfosmc": "T2F-SFOSMC (reconstructed)",
    "impedance": "joint impedance, damps q̇ (libfranka)",
    "impedance_ed": "joint impedance, damps ė (libfranka gains)",
    "ctpd": "computed-torque PD",
}


def controller_schema(name: str) -> Schema:
    return _lookup(name).schema


def _lookup(name: str) -> type[Controller]:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ParameterError(f"unknown controller '{name}'; allowed: {', '.join(CONTROLLERS)}") from None


def make_controller(name: str, model: RobotModel, params=None, robot_adds_gravity: bool = False, **kwargs) -> Controller:
    """Build a registered controller with validated parameters (``params`` without the name prefix)."""
    return _lookup(name)(model, params, robot_adds_gravity=robot_adds_gravity, **kwargs)
