"""Rigid-body models: M(q), C(q, q̇), G(q) and the nonlinear effects C q̇ + G.

Convention everywhere: ``M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + ξ`` (SI units: rad, rad/s, N·m, kg·m²).

* :class:`TwoLinkModel` — the paper's 2-DOF arm (Sec. 5.1) as printed, with the standard Coriolis
  matrix (the printed B is inconsistent; see ``PAPER_NOTES.md``).
* :class:`PinocchioModel` — any URDF through Pinocchio; by default the example-robot-data Panda,
  7 arm joints, fingers locked at zero.
* :class:`ScaledModel` — a model whose M, C, G are a factor times another's: how the paper's
  "M0 = 0.2 M, B0 = 0.2 B, G0 = 0.2 G" model uncertainty is applied.
"""
from __future__ import annotations

import glob
import math
import os
import site
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.params import Param, Schema

__all__ = [
    "RobotModel",
    "TwoLinkModel",
    "TWO_LINK_SCHEMA",
    "PinocchioModel",
    "ScaledModel",
    "panda_urdf_path",
    "PANDA_ARM_JOINTS",
]

PANDA_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))


class RobotModel:
    """Interface of a rigid-body model with ``n`` joints."""

    n: int
    joint_names: tuple[str, ...]

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        """M(q) [kg·m²], symmetric positive definite, shape (n, n)."""
        raise NotImplementedError

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:  # pragma: no cover
        """C(q, q̇) [kg·m²/s] with Ṁ − 2C skew-symmetric, shape (n, n)."""
        raise NotImplementedError

    def gravity(self, q: np.ndarray) -> np.ndarray:  # pragma: no cover
        """G(q) [N·m], shape (n,)."""
        raise NotImplementedError

    def nonlinear_effects(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q̇) q̇ + G(q) [N·m]."""
        return self.coriolis(q, dq) @ dq + self.gravity(q)

    def terms(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, C q̇, G) at one state — one call for a controller step."""
        return self.mass_matrix(q), self.coriolis(q, dq) @ dq, self.gravity(q)

    def dynamics(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, nle = C q̇ + G, G) at one state: the terms a control step needs, in the fewest calls.
        The caller must not modify them."""
        M, Cdq, G = self.terms(q, dq)
        return M, Cdq + G, G

    def regularized_inverse(self, d) -> Callable[[np.ndarray, float], np.ndarray]:
        """A function ``W(q, c) = (M(q) + c·diag(d))⁻¹`` [1/(kg·m²)] for a fixed vector ``d`` ≥ 0 and a
        scalar ``c`` ≥ 0 (the observer's implicit-Euler step with d = X⁻¹, c = dt). Generic: a dense
        inverse; :class:`PinocchioModel` uses Pinocchio's ``computeMinverse`` on a model copy whose
        rotor inertia (armature) is c·d."""
        d = np.array(d, dtype=float)

        def W(q, c):
            return np.linalg.inv(self.mass_matrix(q) + np.diag(c * d))
        return W

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = M⁻¹ (τ − C q̇ − G) [rad/s²]."""
        M, Cdq, G = self.terms(q, dq)
        return np.linalg.solve(M, tau - Cdq - G)


TWO_LINK_SCHEMA = Schema(
    "two_link_model",
    (
        Param("m1", float, 1.0, "kg", "mass of link 1 (Table 1)", lo=0.0, lo_open=True),
        Param("m2", float, 1.0, "kg", "mass of link 2 (Table 1)", lo=0.0, lo_open=True),
        Param("l1", float, 0.4, "m", "length of link 1 (Table 1)", lo=0.0, lo_open=True),
        Param("l2", float, 0.2, "m", "length of link 2 (Table 1)", lo=0.0, lo_open=True),
        Param("J2", float, 5.0, "kg·m²", "inertia term of link 2 in M22 (Table 1; J1 never appears)", lo=0.0),
        Param("g", float, 9.8, "m/s²", "gravitational acceleration (Table 1)", lo=0.0),
    ),
)


#: the two-link arm's constants for the C, in the order of TWOLINK_CONSTS (adbsmc_ros/core/csrc/twolink.h):
#: every term of M, C q̇, G is one of them times cos q2, sin q2, cos q1 or cos(q1 + q2), or one of them
TWO_LINK_CONSTANTS = (("m11_0", 1), ("m11_c2", 1), ("m12_0", 1), ("m12_c2", 1), ("m22", 1), ("h_s2", 1),
                      ("g1_c1", 1), ("g2_c12", 1))


class TwoLinkModel(RobotModel):
    """The paper's 2-DOF manipulator (Sec. 5.1), M and G exactly as printed.

    .. math::
        M_{11} = (m_1+m_2) l_1^2 + m_2 l_2^2 + 2 m_2 l_1 l_2 \\cos q_2,\\quad
        M_{12} = m_2 l_2^2 + m_2 l_1 l_2 \\cos q_2,\\quad M_{22} = m_2 l_2^2 + J_2

        G_1 = (m_1 l_2 + m_2 l_1) g \\cos q_1 + m_2 l_2 g \\cos(q_1+q_2),\\quad
        G_2 = m_2 l_2 g \\cos(q_1 + q_2)

    Coriolis: the standard matrix for this M, with h = m₂ l₁ l₂ sin q₂,
    C = [[−h q̇₂, −h (q̇₁+q̇₂)], [h q̇₁, 0]] (the printed B₁₂ and B₂₁ are slips; PAPER_NOTES.md).
    """

    n = 2
    joint_names = ("joint1", "joint2")

    def __init__(self, params=None, **overrides):
        p = TWO_LINK_SCHEMA.resolve({**dict(params or {}), **overrides})
        self.params = p
        self.m1, self.m2, self.l1, self.l2, self.J2, self.g = p.m1, p.m2, p.l1, p.l2, p.J2, p.g
        from adbsmc_ros.core import compiled  # (docs/speed.md: dynamics' compiled twin, bit for bit)

        self._kern = compiled.load("adbsmc_ros.core._kernels")
        self._P = self.kernel_terms("dynamics")

    def kernel_terms(self, form: str) -> np.ndarray:
        """The arm's constants for the C (TWO_LINK_CONSTANTS; adbsmc_ros/core/csrc/twolink.h), each computed
        as the Python it stands for computes it: ``form`` "dynamics" as :meth:`dynamics` (with l²), "fd2" as
        :meth:`fd2` (with l·l), so that each kernel is its reference's operations, bit for bit."""
        from adbsmc_ros.core import compiled

        m1, m2, l1, l2, J2, g = self.m1, self.m2, self.l1, self.l2, self.J2, self.g
        if form == "dynamics":
            m11_0, m12_0, m22 = (m1 + m2) * l1**2 + m2 * l2**2, m2 * l2**2, m2 * l2**2 + J2
        elif form == "fd2":
            m11_0, m12_0, m22 = (m1 + m2) * l1 * l1 + m2 * l2 * l2, m2 * l2 * l2, m2 * l2 * l2 + J2
        else:
            raise ValueError(f"kernel_terms: form must be 'dynamics' or 'fd2', got {form!r}")
        return compiled.pack(TWO_LINK_CONSTANTS, 2, m11_0=m11_0, m11_c2=2.0 * l1 * l2 * m2, m12_0=m12_0,
                             m12_c2=m2 * l1 * l2, m22=m22, h_s2=m2 * l1 * l2, g1_c1=(m1 * l2 + m2 * l1) * g,
                             g2_c12=m2 * l2 * g)

    def mass_matrix(self, q):
        c2 = np.cos(q[1])
        m1, m2, l1, l2 = self.m1, self.m2, self.l1, self.l2
        m11 = (m1 + m2) * l1**2 + m2 * l2**2 + 2.0 * l1 * l2 * m2 * c2
        m12 = m2 * l2**2 + m2 * l1 * l2 * c2
        m22 = m2 * l2**2 + self.J2
        return np.array([[m11, m12], [m12, m22]])

    def coriolis(self, q, dq):
        h = self.m2 * self.l1 * self.l2 * np.sin(q[1])
        return np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])

    def gravity(self, q):
        c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        return np.array([(m1 * l2 + m2 * l1) * g * c1 + m2 * l2 * g * c12, m2 * l2 * g * c12])

    def fd2(self, q1, q2, v1, v2, t1, t2, scale=1.0):
        """Fast scalar forward dynamics of a plant whose M, C, G are ``scale`` × this model's:
        returns (q̈1, q̈2) for torques (t1, t2). Same result as ``forward_dynamics`` (tested)."""
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        c2, s2 = math.cos(q2), math.sin(q2)
        m11 = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + 2.0 * l1 * l2 * m2 * c2
        m12 = m2 * l2 * l2 + m2 * l1 * l2 * c2
        m22 = m2 * l2 * l2 + self.J2
        h = m2 * l1 * l2 * s2
        c12 = math.cos(q1 + q2)
        g2 = m2 * l2 * g * c12
        g1 = (m1 * l2 + m2 * l1) * g * math.cos(q1) + g2
        r1 = t1 / scale - (-h * v2 * v1 - h * (v1 + v2) * v2) - g1
        r2 = t2 / scale - (h * v1 * v1) - g2
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def dynamics(self, q, dq):
        """(M, nle = C q̇ + G, G) in scalar arithmetic (the same formulas as :meth:`mass_matrix`,
        :meth:`coriolis`, :meth:`gravity`; equal to round-off, tested). Compiled when the kernels are
        built (the same operations, bit for bit: test/unit/core/test_compiled.py)."""
        if self._kern is not None:
            out = self._kern.two_link(q, dq, self._P)
            if out is not None:
                return out
        q1, q2 = float(q[0]), float(q[1])
        v1, v2 = float(dq[0]), float(dq[1])
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        c2 = math.cos(q2)
        m11 = (m1 + m2) * l1**2 + m2 * l2**2 + 2.0 * l1 * l2 * m2 * c2
        m12 = m2 * l2**2 + m2 * l1 * l2 * c2
        m22 = m2 * l2**2 + self.J2
        h = m2 * l1 * l2 * math.sin(q2)
        c12 = math.cos(q1 + q2)
        g2 = m2 * l2 * g * c12
        g1 = (m1 * l2 + m2 * l1) * g * math.cos(q1) + g2
        return (np.array([[m11, m12], [m12, m22]]),
                np.array([-h * v2 * v1 - h * (v1 + v2) * v2 + g1, h * v1 * v1 + g2]),
                np.array([g1, g2]))

    def regularized_inverse(self, d):
        """(M(q) + c·diag(d))⁻¹ in closed form (2×2)."""
        d0, d1 = (float(x) for x in np.asarray(d, dtype=float).reshape(2))
        m1, m2, l1, l2 = self.m1, self.m2, self.l1, self.l2

        def W(q, c):
            c2 = math.cos(float(q[1]))
            a = (m1 + m2) * l1**2 + m2 * l2**2 + 2.0 * l1 * l2 * m2 * c2 + c * d0
            b = m2 * l2**2 + m2 * l1 * l2 * c2
            e = m2 * l2**2 + self.J2 + c * d1
            det = a * e - b * b
            return np.array([[e / det, -b / det], [-b / det, a / det]])
        return W

    def mass_matrix_dot(self, q, dq):
        """Ṁ(q, q̇) (analytic), for the Property 3 test."""
        s2 = np.sin(q[1])
        h = self.m2 * self.l1 * self.l2
        return np.array([[-2.0 * h * s2 * dq[1], -h * s2 * dq[1]], [-h * s2 * dq[1], 0.0]])


class ScaledModel(RobotModel):
    """M, C, G of ``base`` multiplied by ``factor`` (model uncertainty as a relative mismatch)."""

    def __init__(self, base: RobotModel, factor: float):
        if not np.isfinite(factor) or factor <= 0.0:
            raise ValueError(f"ScaledModel factor must be finite and > 0, got {factor!r}")
        self.base, self.factor = base, float(factor)
        self.n, self.joint_names = base.n, base.joint_names

    def mass_matrix(self, q):
        return self.factor * self.base.mass_matrix(q)

    def coriolis(self, q, dq):
        return self.factor * self.base.coriolis(q, dq)

    def gravity(self, q):
        return self.factor * self.base.gravity(q)

    def fd2(self, q1, q2, v1, v2, t1, t2, scale=1.0):
        return self.base.fd2(q1, q2, v1, v2, t1, t2, scale * self.factor)

    def dynamics(self, q, dq):
        M, nle, G = self.base.dynamics(q, dq)
        f = self.factor
        return f * M, f * nle, f * G

    def regularized_inverse(self, d):
        """(f M + c D)⁻¹ = (M + (c/f) D)⁻¹ / f, through the base model's routine."""
        f = self.factor
        W_base = self.base.regularized_inverse(d)

        def W(q, c):
            return W_base(q, c / f) / f
        return W


def _erd_roots() -> list[str]:
    roots = []
    for base in [sys.prefix, *site.getsitepackages(), site.getusersitepackages()]:
        roots += glob.glob(os.path.join(base, "**", "cmeel.prefix", "share", "example-robot-data", "robots"),
                           recursive=False)
        roots += glob.glob(os.path.join(base, "cmeel.prefix", "share", "example-robot-data", "robots"))
        roots += glob.glob(os.path.join(base, "share", "example-robot-data", "robots"))
    for env in ("EXAMPLE_ROBOT_DATA_MODEL_DIR",):
        if os.environ.get(env):
            roots.insert(0, os.environ[env])
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + ["/opt/openrobots", "/opt/ros/jazzy"]:
        if prefix:
            roots.append(os.path.join(prefix, "share", "example-robot-data", "robots"))
    seen, out = set(), []
    for r in roots:
        if r not in seen and os.path.isdir(r):
            seen.add(r)
            out.append(r)
    return out


def panda_urdf_path() -> str:
    """Path of example-robot-data's ``panda_description/urdf/panda.urdf``."""
    for root in _erd_roots():
        path = os.path.join(root, "panda_description", "urdf", "panda.urdf")
        if os.path.exists(path):
            return path
    raise FileNotFoundError(
        "example-robot-data's panda.urdf not found; install it (pip install example-robot-data, "
        "or the robotpkg/ROS package) or set EXAMPLE_ROBOT_DATA_MODEL_DIR to its robots/ folder"
    )


@dataclass
class _PinState:
    model: object
    data: object


class PinocchioModel(RobotModel):
    """A Pinocchio model from a URDF, reduced to the listed joints (others locked at zero).

    ``armature`` (per joint, kg·m²; default: the URDF's, none) is the reflected rotor inertia added
    to the diagonal of M. ``M`` from CRBA (symmetrised), ``C`` from ``computeCoriolisMatrix``, ``G`` from
    ``computeGeneralizedGravity``; ``nonlinear_effects`` from ``nonLinearEffects`` (= RNEA(q, q̇, 0)).
    The model and its ``Data`` are built once; the per-cycle path only fills arrays.
    """

    def __init__(self, urdf_path: str | None = None, joint_names=PANDA_ARM_JOINTS, gravity=(0.0, 0.0, -9.81),
                 armature=None):
        import pinocchio as pin

        self._pin = pin
        self.urdf_path = urdf_path or panda_urdf_path()
        full = pin.buildModelFromUrdf(self.urdf_path)
        names = [full.names[i] for i in range(1, full.njoints)]
        missing = [j for j in joint_names if j not in names]
        if missing:
            raise ValueError(f"joints {missing} not in {self.urdf_path}; it has {names}")
        lock = [full.getJointId(nm) for nm in names if nm not in joint_names]
        q_ref = pin.neutral(full)
        model = pin.buildReducedModel(full, lock, q_ref) if lock else full
        model.gravity.linear = np.asarray(gravity, dtype=float)
        if armature is not None:  # reflected rotor inertia [kg·m²] on the diagonal of M (CRBA and ABA add it)
            a = np.asarray(armature, dtype=float).reshape(-1)
            if a.shape != (model.nv,) or not np.all(np.isfinite(a)) or np.any(a < 0.0):
                raise ValueError(f"armature must be {model.nv} finite values >= 0, got {a.tolist()}")
            model.armature = a
        if model.nq != model.nv:
            raise ValueError("PinocchioModel supports revolute/prismatic joints only (nq == nv)")
        order = [model.names[i] for i in range(1, model.njoints)]
        if tuple(order) != tuple(joint_names):
            raise ValueError(f"joint order in the URDF is {order}, asked for {list(joint_names)}")
        self.model = model
        self.data = model.createData()
        self.n = model.nv
        self.joint_names = tuple(joint_names)
        self.lower = np.array(model.lowerPositionLimit)
        self.upper = np.array(model.upperPositionLimit)
        # this Pinocchio's crba fills both triangles (its Python binding symmetrises); check once, so the
        # lean path can skip the symmetrisation the generic mass_matrix does
        q_test = pin.neutral(model) + 0.3
        M_test = pin.crba(model, self.data, q_test)
        self._crba_symmetric = bool(np.array_equal(M_test, M_test.T))

    def mass_matrix(self, q):
        M = self._pin.crba(self.model, self.data, np.asarray(q, dtype=float))
        M = np.triu(M) + np.triu(M, 1).T
        return M

    def coriolis(self, q, dq):
        return np.array(self._pin.computeCoriolisMatrix(self.model, self.data, np.asarray(q, float), np.asarray(dq, float)))

    def gravity(self, q):
        return np.array(self._pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)))

    def nonlinear_effects(self, q, dq):
        return np.array(self._pin.nonLinearEffects(self.model, self.data, np.asarray(q, float), np.asarray(dq, float)))

    def terms(self, q, dq):
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        M = self.mass_matrix(q)
        G = self.gravity(q)
        nle = self.nonlinear_effects(q, dq)
        return M, nle - G, G

    def dynamics(self, q, dq):
        """(M, nle, G) from ``crba``, ``nonLinearEffects`` and ``computeGeneralizedGravity`` on the one
        cached ``Data`` (``q``, ``dq``: float64 arrays of length n; no conversion on this path)."""
        pin, model, data = self._pin, self.model, self.data
        M = pin.crba(model, data, q)
        if not self._crba_symmetric:
            M = np.triu(M) + np.triu(M, 1).T
        return M, pin.nonLinearEffects(model, data, q, dq), pin.computeGeneralizedGravity(model, data, q)

    def regularized_inverse(self, d):
        """``W(q, c) = (M(q) + c·diag(d))⁻¹`` from ``computeMinverse`` on a copy of the model whose
        armature (rotor inertia, added to M's diagonal by every Pinocchio algorithm) is c·d; the
        armature is rewritten only when c changes."""
        pin = self._pin
        d = np.array(d, dtype=float)
        if d.shape != (self.n,) or not np.all(np.isfinite(d)) or np.any(d < 0.0):
            raise ValueError(f"regularized_inverse needs {self.n} finite values >= 0, got {d!r}")
        model = pin.Model(self.model)
        base = np.array(model.armature, dtype=float)
        data = model.createData()
        last = [None]

        def W(q, c):
            if c != last[0]:
                model.armature = base + c * d
                last[0] = c
            return pin.computeMinverse(model, data, q)
        return W

    def rnea(self, q, dq, ddq):
        return np.array(self._pin.rnea(self.model, self.data, np.asarray(q, float), np.asarray(dq, float), np.asarray(ddq, float)))

    def aba(self, q, dq, tau):
        return np.array(self._pin.aba(self.model, self.data, np.asarray(q, float), np.asarray(dq, float), np.asarray(tau, float)))

    def frame_jacobian(self, frame: str, q) -> np.ndarray:
        """6×n world-aligned Jacobian of a frame (linear rows first)."""
        pin = self._pin
        fid = self.model.getFrameId(frame)
        if fid >= self.model.nframes:
            raise ValueError(f"frame '{frame}' not in the model")
        q = np.asarray(q, float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return np.array(pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
