"""The controller interface every law implements: :class:`Controller` (validation, the gravity
convention and the lean input block, once), its state, :class:`Reference`, and the element-wise
helpers sig, fal, sat. docs/baselines.md; the compiled step (``compiled``): docs/speed.md.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import numpy as np
from adbsmc_ros.core import compiled
from adbsmc_ros.core.models import RobotModel
from adbsmc_ros.core.params import Params, Schema


# ufuncs of the hot path, bound once (a module global is cheaper to reach than ``np.<name>``)
_abs, _power, _multiply, _add, _subtract, _maximum = np.abs, np.power, np.multiply, np.add, np.subtract, np.maximum
MAX_COMPILED_JOINTS = 64  # the kernels' stack buffers (KMAXN in core/csrc/kmem.h)


def per_joint(v, n: int) -> np.ndarray:
    """A parameter (scalar or n values) as n float64 values (a kernel's constant)."""
    return np.array(np.broadcast_to(np.asarray(v, dtype=float), (n,)), dtype=float)


def sig(x, gamma):
    """sig^γ(x) = |x|^γ sign(x), element-wise."""
    return np.abs(x) ** gamma * np.sign(x)


def fal(x, a, delta):
    """Han's fal(x, a, δ): |x|^a sign(x) for |x| > δ, x / δ^(1−a) for |x| ≤ δ (continuous at δ)."""
    x = np.asarray(x, dtype=float)
    ax = np.abs(x)
    return np.where(ax > delta, ax ** a * np.sign(x), x / delta ** (1.0 - a))


def sat(x):
    """Saturation: clip to [−1, 1]."""
    return np.clip(x, -1.0, 1.0)


def _sat(x):
    """:func:`sat` of an array, in place (two ufuncs: faster than ``np.clip`` on a few values)."""
    np.maximum(x, -1.0, out=x)
    return np.minimum(x, 1.0, out=x)


@dataclass(frozen=True)
class Reference:
    """Desired joint trajectory sample: q_d [rad], q̇_d [rad/s], q̈_d [rad/s²]."""

    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray

    @classmethod
    def of(cls, q_d, dq_d, ddq_d) -> "Reference":
        """``Reference(q_d, dq_d, ddq_d)``, the same frozen object, without the dataclass's three
        ``object.__setattr__`` calls (per control cycle: the references and the offline runners)."""
        ref = _new_reference(cls)
        ref.__dict__.update(q_d=q_d, dq_d=dq_d, ddq_d=ddq_d)
        return ref


_new_reference = object.__new__


@dataclass
class ControllerState:
    """Common state: time of the last step and the last command (for the observer)."""

    t_last: float | None = None
    tau_last: np.ndarray | None = None  # torque the plant received over the last period, gravity included
    G_last: np.ndarray | None = None    # the model's G at the last step (to add back to a sent command)

    def copy(self):
        return copy.deepcopy(self)


class Controller:
    """Base class: validation of inputs and the gravity convention; subclasses implement ``_law``.

    ``_law(t, dt, M, nle, G)`` reads the validated inputs from ``self._q, self._dq, self._q_d, self._dq_d,
    self._ddq_d`` (rows of one preallocated block) and the errors ``self._e = q − q_d``,
    ``self._de = q̇ − q̇_d``, and returns τ including G (nle = C q̇ + G) and the diagnostics dict.

    The compiled path (``compiled``: :func:`adbsmc_ros.core.compiled.enabled` when the law was built): a
    subclass implements ``_law_compiled`` (a C kernel of ``adbsmc_ros/core/_kernels.c`` on the same
    buffers, τ − G, the finite check and the applied torque included) and calls :meth:`_init_compiled`
    at the end of its ``__init__``; ``_law`` stays the reference it is tested against.
    """

    name = "base"
    schema: Schema = Schema("controller", ())
    reconstructed = False
    uses_observer = False

    def __init__(self, model: RobotModel, params=None, robot_adds_gravity: bool = False):
        self.model = model
        self.n = model.n
        if isinstance(params, Params):
            params = dict(params)
        self.params = self.schema.resolve(params or {}, n_joints=self.n, prefix=self.name + ".")
        self.robot_adds_gravity = bool(robot_adds_gravity)
        n = self.n
        self._shape = (n,)
        self._X = np.zeros((5, n))  # q, dq, q_d, dq_d, ddq_d of the current step
        self._q, self._dq, self._q_d, self._dq_d, self._ddq_d = self._X
        self._X01, self._X23 = self._X[0:2], self._X[2:4]
        self._X_flat = self._X.reshape(-1)
        self._finite5, self._finite = np.zeros(5 * n, dtype=bool), np.zeros(n, dtype=bool)
        self._set_error_buffer(np.zeros(2 * n))
        self._diag: dict = {}
        self.compiled = False
        self.state = self._initial_state()

    def _set_error_buffer(self, buf) -> None:
        """Where the step writes [e, ė] (2n contiguous values; a subclass may pass a view of its own)."""
        n = self.n
        self._E_flat = buf
        self._E = buf.reshape(2, n)
        self._e, self._de = self._E

    def _init_compiled(self) -> None:
        """Take the compiled path if :func:`~adbsmc_ros.core.compiled.enabled` (and the kernels handle
        this many joints): the kernel's constants and buffers."""
        kern = compiled.load("adbsmc_ros.core._kernels")
        if kern is None or self.n > MAX_COMPILED_JOINTS:
            return
        self._kern = kern
        self._compiled_setup()
        self.compiled = True

    def _compiled_setup(self) -> None:  # pragma: no cover - interface
        """Constants and buffers of the kernel."""
        raise NotImplementedError

    def _law_compiled(self, t, dt, M, nle, G, out, tau_last) -> bool:  # pragma: no cover - interface
        """The law, τ − G (when the robot adds it) into ``out`` and τ into ``tau_last`` (only when finite);
        returns whether ``out`` is finite."""
        raise NotImplementedError

    # subclasses
    def _initial_state(self):
        return ControllerState()

    def _law(self, t, dt, M, nle, G):  # pragma: no cover - interface
        """Return (tau_full, diag): tau_full includes G (the gravity convention is applied after)."""
        raise NotImplementedError

    # interface
    def reset(self, t0: float = 0.0, q0=None, dq0=None) -> None:
        """Clear the internal state; ``q0``, ``dq0`` are the first measured state (may be None)."""
        self.state = self._initial_state()
        self._on_reset(t0, None if q0 is None else np.asarray(q0, float), None if dq0 is None else np.asarray(dq0, float))

    def _on_reset(self, t0, q0, dq0):
        pass

    def _reject(self, q, dq, ref):
        """The slow check that names the bad input (only reached when the fast one failed)."""
        for nm, v in (("q", q), ("dq", dq), ("q_d", ref.q_d), ("dq_d", ref.dq_d), ("ddq_d", ref.ddq_d)):
            v = np.asarray(v, dtype=float)
            if v.shape != (self.n,):
                raise ValueError(f"{self.name}: {nm} must have shape ({self.n},), got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"{self.name}: {nm} is not finite: {v}")
        raise ValueError(f"{self.name}: invalid input")  # pragma: no cover - the fast check has no other cause

    def _load(self, q, dq, ref) -> None:
        """Copy the inputs into the (5, n) block: shapes exact, values finite, else ``ValueError``."""
        shp, nd = self._shape, np.ndarray
        q_d, dq_d, ddq_d = ref.q_d, ref.dq_d, ref.ddq_d
        if not (type(q) is nd and q.shape == shp and type(dq) is nd and dq.shape == shp
                and type(q_d) is nd and q_d.shape == shp and type(dq_d) is nd and dq_d.shape == shp
                and type(ddq_d) is nd and ddq_d.shape == shp):
            # lists, tuples, other shapes: the exact shape is required (no broadcasting)
            for v in (q, dq, q_d, dq_d, ddq_d):
                if np.shape(v) != shp:
                    self._reject(q, dq, ref)
        X = self._X
        try:
            X[0], X[1], X[2], X[3], X[4] = q, dq, q_d, dq_d, ddq_d
        except (TypeError, ValueError):
            self._reject(q, dq, ref)
        np.isfinite(self._X_flat, out=self._finite5)
        if not self._finite5.all():
            self._reject(q, dq, ref)

    def step(self, t: float, q, dq, ref: Reference):
        """One control step at time ``t`` [s]; returns (tau [N·m], diagnostics dict)."""
        if self.compiled:
            return self._step_compiled(t, q, dq, ref)
        self._load(q, dq, ref)
        st = self.state
        t = float(t)
        dt = 0.0 if st.t_last is None else t - st.t_last
        if dt < 0.0:
            raise ValueError(f"{self.name}: time went backwards ({st.t_last} -> {t})")
        np.subtract(self._X01, self._X23, out=self._E)
        M, nle, G = self.model.dynamics(self._q, self._dq)
        tau_full, diag = self._law(t, dt, M, nle, G)
        tau = np.subtract(tau_full, G) if self.robot_adds_gravity else tau_full.copy()
        np.isfinite(tau, out=self._finite)
        if not self._finite.all():
            raise FloatingPointError(f"{self.name}: non-finite torque at t={t}: {tau}")
        st.t_last = t
        # until told otherwise (set_applied_torque): its own output was applied
        if st.tau_last is None:
            st.tau_last = tau_full.copy()
        else:
            st.tau_last[:] = tau_full
        st.G_last = G
        return tau, diag

    def _step_compiled(self, t, q, dq, ref):
        """:meth:`step` through the kernels: the same checks, errors and state, the law compiled."""
        loaded = self._kern.load5(q, dq, ref.q_d, ref.dq_d, ref.ddq_d, self._X, self._E_flat)
        if loaded == 0:  # not finite
            self._reject(q, dq, ref)
        elif loaded < 0:  # not five float64 vectors of n values: converted (or rejected) by the numpy path
            self._load(q, dq, ref)
            np.subtract(self._X01, self._X23, out=self._E)
        st = self.state
        t = float(t)
        dt = 0.0 if st.t_last is None else t - st.t_last
        if dt < 0.0:
            raise ValueError(f"{self.name}: time went backwards ({st.t_last} -> {t})")
        M, nle, G = self.model.dynamics(self._q, self._dq)
        out = np.empty(self.n)
        tau_last = st.tau_last
        if tau_last is None:  # the first step: kept only if finite, as by the numpy path
            tau_last = np.empty(self.n)
            if not self._law_compiled(t, dt, M, nle, G, out, tau_last):
                raise FloatingPointError(f"{self.name}: non-finite torque at t={t}: {out}")
            st.tau_last = tau_last
        elif not self._law_compiled(t, dt, M, nle, G, out, tau_last):
            raise FloatingPointError(f"{self.name}: non-finite torque at t={t}: {out}")
        st.t_last = t
        st.G_last = G
        return out, self._diag

    def set_applied_torque(self, tau_sent) -> None:
        """The command that really went out after the last :meth:`step` (after a smooth start, rate clip
        or clamp), in the convention of ``step``'s output (without G when the robot adds it). The
        observer then integrates with the torque the plant received instead of the law's output, so a
        clipped command is not mistaken for a disturbance."""
        st = self.state
        if st.G_last is None:
            raise RuntimeError(f"{self.name}: set_applied_torque() before the first step()")
        if self.compiled and self._kern.applied(tau_sent, st.G_last, self.robot_adds_gravity, st.tau_last):
            return
        tau_sent = np.asarray(tau_sent, dtype=float)
        if tau_sent.shape != self._shape or not np.isfinite(tau_sent).all():
            raise ValueError(f"{self.name}: applied torque must be {self.n} finite values, got {tau_sent}")
        if self.robot_adds_gravity:
            np.add(tau_sent, st.G_last, out=st.tau_last)
        else:
            st.tau_last[:] = tau_sent
