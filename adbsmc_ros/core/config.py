"""The controller's setup file (config/panda.yaml, config/fr3.yaml): robot, joint names, gravity
convention, control_dt, the reference and every controller's gains, validated on load.
:func:`load_panda_setup` returns a :class:`PandaSetup` whose ``make_controller(name, model)`` builds a
validated controller. docs/parameters.md, docs/panda_experiments.md.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping
import numpy as np
from adbsmc_ros.core.controllers import CONTROLLERS, Controller, Reference, make_controller
from adbsmc_ros.core.models import PANDA_ARM_JOINTS, RobotModel
from adbsmc_ros.core.observer_gain import observer_bandwidths, observer_gain_from_bandwidth
from adbsmc_ros.core.params import (
    Param,
    ParameterError,
    Params,
    Schema,
    config_path,
    load_param_file,
    require_keys_known,
    split_prefix,
)
from adbsmc_ros.core.references import JOINT_SINUSOID_SCHEMA, JointSinusoid
from adbsmc_ros.core.franka_limits import FRANKA_N_JOINTS

N = FRANKA_N_JOINTS


PANDA_SCHEMA = Schema(
    "panda_setup",
    (
        Param("robot", str, "panda", "", "the arm: panda, fr3 or a path to a 7-joint .urdf (adbsmc_ros.core.robots)"),
        Param("robot_description", str, "", "", "URDF text of the arm (franka_ros2's robot_description); "
              "when given it is the model and 'robot' only names it"),
        Param("joint_names", str, list(PANDA_ARM_JOINTS), "", "the 7 arm joints of the model, in order", size=N),
        Param("model_armature", float, [0.0] * N, "kg·m²", "reflected rotor inertia added to the model's M(q) "
              "(the URDFs carry none; 0 = the URDF as is)", lo=0.0, hi=100.0, size=N),
        Param("robot_adds_gravity", bool, True, "", "the robot adds G(q): commands exclude gravity (FCI)"),
        Param("control_dt", float, 0.001, "s", "control period", lo=1e-5, hi=0.1),
        Param("observer_gain", str, "bandwidth", "", "ADBSMC observer gain: bandwidth (the rule below), lmi (Eq. 18, "
              "adbsmc observer-gain) or table1 (Table 1's 1/rho_bar, joint 2's value on joints 2-7)",
              choices=("bandwidth", "lmi", "table1")),
        Param("observer_bandwidth", float, 50.0, "rad/s",
              "ADBSMC observer rule X_inv = bw·diag(M(reference.q0)); 0 = use adbsmc.X_inv as given", lo=0.0, hi=1e4),
    ),
)


@dataclass
class PandaSetup:
    """Validated Panda configuration. ``gains[name]`` are flat (no prefix) and are exactly what
    :meth:`make_controller` uses (for ADBSMC, ``X_inv`` is the rule's result when it applies)."""

    joint_names: tuple[str, ...]
    robot_adds_gravity: bool
    control_dt: float
    controllers: tuple[str, ...]
    gains: dict[str, dict[str, Any]]
    reference_params: Params
    observer_bandwidth: float
    observer_rule: str
    params: Params
    robot: Any = None  # the RobotSpec (adbsmc_ros.core.robots): URDF, joint names, limits
    model: Any = None  # the controller's model of that robot
    reference: Callable[[float], Reference] = field(init=False)

    def __post_init__(self):
        self.reference = JointSinusoid(dict(self.reference_params), n=N)

    def make_controller(self, name: str, model: RobotModel) -> Controller:
        """A validated controller ``name`` for ``model`` (its joints must be ``joint_names``)."""
        if name not in CONTROLLERS:
            raise ParameterError(f"unknown controller '{name}'; allowed: {', '.join(CONTROLLERS)}")
        if tuple(model.joint_names) != tuple(self.joint_names):
            raise ParameterError(f"parameter 'joint_names' = {list(self.joint_names)} does not match the model's "
                                 f"joints {list(model.joint_names)}")
        return make_controller(name, model, self.gains[name], robot_adds_gravity=self.robot_adds_gravity)


def _default_model(spec, armature) -> RobotModel:
    from adbsmc_ros.core.robots import robot_model

    return robot_model(spec, armature)


def load_panda_setup(config: str | None = None, overrides: Mapping[str, Any] | None = None,
                     model: RobotModel | None = None) -> PandaSetup:
    """Read ``config`` (default ``config/panda.yaml``) with flat dotted ``overrides``
    (e.g. ``{"adbsmc.c": [...], "observer_bandwidth": 40.0}``); validate every listed controller."""
    where = config or "panda.yaml"
    flat = load_param_file(config_path(config or "panda"))
    flat.update(dict(overrides or {}))
    require_keys_known(flat, tuple(CONTROLLERS) + ("reference",), PANDA_SCHEMA.names + ("controllers",), where)
    ctrl = flat.pop("controllers", list(CONTROLLERS))
    if not isinstance(ctrl, (list, tuple)) or not ctrl:
        raise ParameterError("parameter 'controllers' must be a non-empty list of controller names")
    for c in ctrl:
        if c not in CONTROLLERS:
            raise ParameterError(f"parameter 'controllers' has unknown controller {c!r}; allowed: {', '.join(CONTROLLERS)}")
    from adbsmc_ros.core.robots import robot_spec

    top = {k: v for k, v in flat.items() if "." not in k}
    spec = robot_spec(top.get("robot", "panda"), top.get("robot_description", ""))
    top.setdefault("joint_names", list(spec.joint_names))  # the robot's, unless the file names them
    p = PANDA_SCHEMA.resolve(top, n_joints=N)
    ref_p = JOINT_SINUSOID_SCHEMA.resolve(split_prefix(flat, "reference"), n_joints=N, prefix="reference.")
    gains = {name: split_prefix(flat, name) for name in CONTROLLERS}
    model = model or _default_model(spec, p.model_armature)
    if tuple(model.joint_names) != tuple(p.joint_names):
        raise ParameterError(f"parameter 'joint_names' = {list(p.joint_names)} does not match the model's "
                             f"joints {list(model.joint_names)}")
    if p.observer_gain == "lmi":
        from adbsmc_ros.core.observer_gain import lmi_gain

        if spec.name not in ("panda", "fr3"):
            raise ParameterError(f"parameter 'observer_gain' = 'lmi': Eq. 18's design (joint box, velocity limits) "
                                 f"is defined for robot panda and fr3, not {spec.name!r}; use 'bandwidth'")
        try:
            X_inv = lmi_gain(spec.name, model, ref_p.q0)
        except ValueError as exc:
            raise ParameterError(f"parameter 'observer_gain' = 'lmi': {exc}") from None
        lam = observer_bandwidths(model, ref_p.q0, X_inv)
        gains["adbsmc"]["X_inv"] = X_inv.tolist()
        rule = (f"X_inv from Eq. 18's LMI (mass-weighted psi, home ± 0.3 rad, cap 300 rad/s) = "
                f"{np.round(X_inv, 4).tolist()}; eig(X_inv M(q0)^-1) = {lam.min():.1f} .. {lam.max():.1f} 1/s")
    elif p.observer_gain == "table1":
        X_inv = np.array([125.0] + [212.77] * (N - 1))
        gains["adbsmc"]["X_inv"] = X_inv.tolist()
        rule = "X_inv = Table 1's 1/rho_bar (joint 1: 125, joints 2-7: 212.77); diverges on the Panda (PAPER_NOTES.md)"
    elif p.observer_bandwidth > 0.0:
        X_inv = observer_gain_from_bandwidth(model, ref_p.q0, p.observer_bandwidth)
        lam = observer_bandwidths(model, ref_p.q0, X_inv)
        gains["adbsmc"]["X_inv"] = X_inv.tolist()
        rule = (f"X_inv = {p.observer_bandwidth:g} rad/s * diag(M(q0)) = {np.round(X_inv, 4).tolist()}; "
                f"eig(X_inv M(q0)^-1) = {lam.min():.1f} .. {lam.max():.1f} 1/s")
    else:
        rule = "X_inv as given in adbsmc.X_inv"
    setup = PandaSetup(tuple(p.joint_names), bool(p.robot_adds_gravity), float(p.control_dt), tuple(ctrl), gains,
                       ref_p, float(p.observer_bandwidth), rule, p, spec, model)
    for name in CONTROLLERS:  # validate every controller's gains now: a bad value stops before any run
        setup.make_controller(name, model)
    return setup
