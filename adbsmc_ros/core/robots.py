"""Which robot: the Panda (FER), the FR3 or any 7-joint URDF — model, joint names and limits.

``robot: panda | fr3 | /path/to/robot.urdf`` in the setup file or ``-p robot:=...`` on a node
(``robot_description`` takes precedence when given). :func:`robot_spec` returns a :class:`RobotSpec`
(URDF, joint names, q/q̇/τ limits, τ̇ bound; rad, rad/s, N·m, N·m/s); :func:`robot_model` the cached
:class:`~adbsmc_ros.core.models.PinocchioModel`. Panda limits: libfranka's table (FCI.md); FR3:
Franka's published values; a URDF: its ``<limit>`` tags. Where each comes from: docs/hardware.md.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.franka_limits import FCI_TAU_RATE_MAX, FRANKA_N_JOINTS, FRANKA_TAU_MAX
from adbsmc_ros.core.params import ParameterError

__all__ = ["RobotSpec", "ROBOTS", "robot_spec", "robot_model", "fr3_urdf_path", "FR3_ARM_JOINTS", "HOME",
           "check_per_joint_bound", "FCI_TAU_RATE_MAX", "FRANKA_N_JOINTS", "FRANKA_TAU_MAX"]

FR3_ARM_JOINTS = tuple(f"fr3_joint{i}" for i in range(1, 8))
#: rad, the usual home pose of both arms (franka_ros / franka_ros2)
HOME = (0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397)


@dataclass(frozen=True)
class RobotSpec:
    """A 7-joint arm: where its URDF is, its joint names (as in the URDF) and its limits."""

    name: str
    urdf_path: str
    joint_names: tuple[str, ...]
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    dq_max: tuple[float, ...]
    tau_max: tuple[float, ...]
    tau_rate_max: float
    home: tuple[float, ...]
    limits_source: str


def fr3_urdf_path() -> str:
    return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "models", "fr3.urdf")


def _panda() -> RobotSpec:
    from adbsmc_ros.core.models import PANDA_ARM_JOINTS, panda_urdf_path

    return RobotSpec(
        "panda", panda_urdf_path(), PANDA_ARM_JOINTS,
        q_min=(-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973),
        q_max=(2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973),
        dq_max=(2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
        tau_max=FRANKA_TAU_MAX, tau_rate_max=FCI_TAU_RATE_MAX, home=HOME,
        limits_source="libfranka's Panda (FER) limits (FCI.md)")


def _fr3() -> RobotSpec:
    return RobotSpec(
        "fr3", fr3_urdf_path(), FR3_ARM_JOINTS,
        q_min=(-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159),
        q_max=(2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159),
        dq_max=(2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26),
        tau_max=FRANKA_TAU_MAX, tau_rate_max=FCI_TAU_RATE_MAX, home=HOME,
        limits_source="Franka's published FR3 limits (docs: robot and interface specifications, FR3)")


ROBOTS = {"panda": _panda, "fr3": _fr3}


def _urdf_spec(path: str, name: str | None = None) -> RobotSpec:
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ParameterError(f"parameter 'robot': cannot read URDF {path!r}: {exc}") from None
    joints = {j.get("name"): j for j in root.findall("joint")}
    child_of = {j.find("parent").get("link"): [] for j in joints.values()}
    for j in joints.values():
        child_of.setdefault(j.find("parent").get("link"), []).append(j)
    children = {j.find("child").get("link") for j in joints.values()}
    roots = [ln.get("name") for ln in root.findall("link") if ln.get("name") not in children]
    def longest(link, depth=0):  # revolute joints on the path from link with the most of them
        best = []
        for j in child_of.get(link) or []:
            sub = longest(j.find("child").get("link"), depth + 1) if depth < 200 else []
            here = ([j] if j.get("type") in ("revolute", "continuous") else []) + sub
            if len(here) > len(best):
                best = here
        return best

    chain = longest(roots[0])[:7] if roots else []
    if len(chain) != 7:
        raise ParameterError(f"parameter 'robot': URDF {path!r} has {len(chain)} revolute joints on its longest "
                             f"chain, need 7")
    lim = [j.find("limit") for j in chain]
    if any(x is None for x in lim):
        raise ParameterError(f"parameter 'robot': URDF {path!r}: every arm joint needs a <limit> tag")

    def get(attr):
        return tuple(float(x.get(attr)) for x in lim)

    return RobotSpec(name or os.path.basename(path), path, tuple(j.get("name") for j in chain),
                     get("lower"), get("upper"), get("velocity"), get("effort"), FCI_TAU_RATE_MAX, HOME,
                     f"the <limit> tags of {path}")


def _description_file(xml: str) -> str:
    key = hashlib.sha256(xml.encode()).hexdigest()[:16]
    path = os.path.join(tempfile.gettempdir(), f"adbsmc_ros_robot_description_{key}.urdf")
    if not os.path.exists(path):
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(xml)
        os.replace(tmp, path)
    return path


def robot_spec(robot: str = "panda", robot_description: str = "") -> RobotSpec:
    """The :class:`RobotSpec` of ``robot`` (panda, fr3 or a URDF path), or of ``robot_description``."""
    if robot_description:
        return _urdf_spec(_description_file(robot_description), "robot_description")
    if robot in ROBOTS:
        return ROBOTS[robot]()
    if isinstance(robot, str) and robot.endswith(".urdf"):
        return _urdf_spec(robot)
    raise ParameterError(f"parameter 'robot' = {robot!r}: allowed: {', '.join(ROBOTS)} or a path to a .urdf")


_MODELS: dict[tuple, object] = {}


def robot_model(spec: RobotSpec, armature=None):
    """The :class:`~adbsmc_ros.core.models.PinocchioModel` of ``spec`` (built once per process), with
    ``armature`` [kg·m²] (reflected rotor inertia) added to M when given and not all zero."""
    from adbsmc_ros.core.models import PinocchioModel

    arm = None if armature is None or not np.any(np.asarray(armature, float)) else tuple(float(a) for a in armature)
    key = (spec.urdf_path, spec.joint_names, arm)
    if key not in _MODELS:
        _MODELS[key] = PinocchioModel(spec.urdf_path, spec.joint_names, armature=arm)
    return _MODELS[key]


def check_per_joint_bound(name: str, values, bound, unit: str, source: str, joint_names=None,
                          lower: bool = False) -> None:
    """Raise :class:`ParameterError` naming ``name``, the joint(s) and ``bound`` when a value of ``values`` is
    above its joint's ``bound`` (below it with ``lower``): a robot's rating that a ROS range cannot say
    (the bound differs per joint and per robot). ``source``: where the bound comes from, for the message."""
    v = np.asarray(values, dtype=float)
    b = np.asarray(bound, dtype=float)
    bad = np.flatnonzero(v < b) if lower else np.flatnonzero(v > b)
    if bad.size:
        names = list(joint_names) if joint_names is not None else [f"joint {i + 1}" for i in range(v.size)]
        which = ", ".join(f"{names[i]} {v[i]:g} {unit}" for i in bad)
        word = "below" if lower else "above"
        raise ParameterError(f"parameter '{name}' = {v.tolist()} is {word} {source} at {which}; allowed: each "
                             f"{'≥' if lower else '≤'} {b.tolist()} {unit}")


def within_limits(spec: RobotSpec, q) -> bool:
    q = np.asarray(q, dtype=float)
    return bool(np.all(q >= np.asarray(spec.q_min)) and np.all(q <= np.asarray(spec.q_max)))
