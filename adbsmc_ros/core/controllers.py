"""Joint-space torque controllers behind one interface.

Every controller is built as ``make_controller(name, model, params, robot_adds_gravity=...)`` and used as

    ctrl.reset(t0, q0, dq0)
    tau, diag = ctrl.step(t, q, dq, ref)      # ref: Reference(q_d, dq_d, ddq_d)

``tau`` [N·m] is the command. With ``robot_adds_gravity`` (the Franka Control Interface), the robot
adds its own gravity torque, so the controller leaves its model's G(q) out of the command — and
adds it back where it needs the torque the plant really receives (the observer). ``diag`` is a dict of
named internals (``s``, ``h_hat``, ``K_hat``, ``xi_hat`` … as arrays). ``tau`` is a new array each
step; ``diag`` and its arrays are the controller's own buffers, rewritten by the next ``step`` (the
1 kHz path allocates as little as it can): copy what you keep. The internal state lives in
``ctrl.state``, a dataclass with ``copy()``; ``ctrl.state = saved`` restores it.

The step is lean — inputs copied once into a preallocated (5, n) block and checked for finiteness in
one call, Pinocchio's ``crba``, ``nonLinearEffects`` and ``computeGeneralizedGravity`` on one cached
``Data`` (:meth:`~adbsmc_ros.core.models.RobotModel.dynamics`), in-place numpy — and is tested against
slow, textbook implementations of the same equations (``test/test_lean_step.py``).

Registry names: ``adbsmc``, ``smc``, ``aismc``, ``t2f_sfosmc``, ``impedance`` (damps q̇), ``impedance_ed``
(damps q̇ − q̇_d), ``ctpd``.
SMC, AISMC and T2F-SFOSMC are *reconstructed* standard forms: the paper's refs [26], [27] could not be
read (see ``CONTROL_LAWS.md``).

Convention: plant ``M q̈ + C q̇ + G = τ + ξ``, ``e = q − q_d``; element-wise operations per joint.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from .models import RobotModel
from .observer import DisturbanceObserver, ObserverState
from .params import PER_JOINT, Param, ParameterError, Params, Schema

__all__ = [
    "Reference",
    "Controller",
    "ADBSMC",
    "SMC",
    "AISMC",
    "T2FSFOSMC",
    "JointImpedance",
    "ComputedTorquePD",
    "CONTROLLERS",
    "make_controller",
    "controller_schema",
    "fal",
    "sig",
    "sat",
]


# ufuncs of the hot path, bound once (a module global is cheaper to reach than ``np.<name>``)
_abs, _power, _multiply, _add, _subtract, _maximum = np.abs, np.power, np.multiply, np.add, np.subtract, np.maximum

# -- helper functions --------------------------------------------------------------------------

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


# -- base class ------------------------------------------------------------------------------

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
        self.state = self._initial_state()

    def _set_error_buffer(self, buf) -> None:
        """Where the step writes [e, ė] (2n contiguous values; a subclass may pass a view of its own)."""
        n = self.n
        self._E = buf.reshape(2, n)
        self._e, self._de = self._E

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

    def set_applied_torque(self, tau_sent) -> None:
        """The command that really went out after the last :meth:`step` (after a smooth start, rate clip
        or clamp), in the convention of ``step``'s output (without G when the robot adds it). The
        observer then integrates with the torque the plant received instead of the law's output, so a
        clipped command is not mistaken for a disturbance."""
        st = self.state
        if st.G_last is None:
            raise RuntimeError(f"{self.name}: set_applied_torque() before the first step()")
        tau_sent = np.asarray(tau_sent, dtype=float)
        if tau_sent.shape != self._shape or not np.isfinite(tau_sent).all():
            raise ValueError(f"{self.name}: applied torque must be {self.n} finite values, got {tau_sent}")
        if self.robot_adds_gravity:
            np.add(tau_sent, st.G_last, out=st.tau_last)
        else:
            st.tau_last[:] = tau_sent


# -- ADBSMC -------------------------------------------------------------------------------

ADBSMC_SCHEMA = Schema(
    "adbsmc",
    (
        Param("alpha", float, [18.0, 20.0], "1/rad^(γ1−1)", "surface gain α (Eq. 20; Table 1)", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("beta", float, [7.0, 7.0], "s^γ2/rad^(γ2−1)", "surface gain β (Eq. 20; Table 1)", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("gamma1", float, 1.1, "", "exponent γ1 > γ2 (Eq. 20; Table 1)", lo=1.0, lo_open=True),
        Param("gamma2", float, 1.01, "", "exponent γ2 in (1, 2) (Eq. 20; Table 1)", lo=1.0, hi=2.0, lo_open=True, hi_open=True),
        Param("c", float, [10.0, 5.0], "1/s", "linear reaching gain c (Eq. 25; Table 1)", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("k", float, 0.03, "rad/s^2", "constant reaching gain k (Eq. 25; Table 1)", lo=0.0, lo_open=True),
        Param("a", float, 0.1, "", "fal exponent a (Eqs. 25, 31; Table 1; the paper's n)", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        Param("delta", float, 0.01, "rad", "fal linear zone δ (Eq. 31; Table 1)", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        Param("epsilon", float, [18.0, 20.0, 22.0], "1/s", "leakage ε0, ε1, ε2 (Eq. 27; Table 1)", lo=0.0, lo_open=True, size=3),
        Param("K_hat0", float, [0.1, 0.1, 0.1], "", "initial adaptive gains K̂i(0) > 0 (Eq. 27; not given in the paper)", lo=0.0, lo_open=True, size=3),
        Param("observer", bool, True, "", "use the nonlinear disturbance observer (Sec. 3)"),
        Param("X_inv", float, [125.0, 212.77], "kg·m²/s", "observer gain X⁻¹ = 1/ρ̄ (Table 1: ρ̄ = diag{0.008, 0.0047})", lo=0.0, lo_open=True, size=PER_JOINT),
    ),
)


@dataclass
class ADBSMCState(ControllerState):
    """K̂ (3,), the observer's state, and the last s, ĥ for diagnostics."""

    K_hat: np.ndarray = field(default_factory=lambda: np.zeros(3))
    observer: ObserverState | None = None
    s: np.ndarray | None = None
    h_hat: float = 0.0


class ADBSMC(Controller):
    """Adaptive dynamic-boundary sliding-mode control with a disturbance observer (paper Sec. 4).

    .. math::
        s = e + \\alpha\\,\\mathrm{sig}^{\\gamma_1}(e) + \\beta\\,\\mathrm{sig}^{\\gamma_2}(\\dot e)   \\quad (20)

        \\hat h = \\hat K_0 + \\hat K_1 \\lVert E \\rVert + \\hat K_2 \\lVert E \\rVert^2,\\quad
        \\dot{\\hat K}_i = \\lVert s \\rVert \\lVert E \\rVert^i - \\epsilon_i \\hat K_i   \\quad (26, 27)

        \\tau_{adp} = -c s - (k + \\hat h)\\,\\mathrm{fal}(s, a, \\delta)   \\quad (25)

        \\tau = M \\ddot q_d + C \\dot q + G - \\hat\\xi
              - M (\\beta\\gamma_2)^{-1} (1 + \\alpha\\gamma_1 |e|^{\\gamma_1-1}) \\odot \\mathrm{fal}(\\dot e, 2-\\gamma_2, \\delta)
              + M \\tau_{adp}   \\quad (28\\text{–}30)

    The paper prints ``− M τ_adp``, which is positive feedback: a sign slip (CONTROL_LAWS.md). The
    adaptive law is integrated exactly over each period for a frozen input, so K̂_i stays > 0.
    """

    name = "adbsmc"
    schema = ADBSMC_SCHEMA
    uses_observer = True

    def __init__(self, model, params=None, robot_adds_gravity=False, reaching_sign: float = 1.0):
        super().__init__(model, params, robot_adds_gravity)
        p = self.params
        if not p.gamma1 > p.gamma2:
            raise ParameterError(f"parameter 'adbsmc.gamma1' = {p.gamma1} must be > 'adbsmc.gamma2' = {p.gamma2}")
        # reaching_sign = -1 reproduces the paper's printed "- M tau_adp" (for the sensitivity test only)
        self.reaching_sign = float(reaching_sign)
        self.observer = DisturbanceObserver(model, p.X_inv) if p.observer else None
        n = self.n
        one = np.ones(n)
        alpha, beta = np.broadcast_to(p.alpha, (n,)), np.broadcast_to(p.beta, (n,))
        # constants of the lean step (see _law)
        self._exp_E = np.concatenate([(p.gamma1 - 1.0) * one, (p.gamma2 - 1.0) * one])  # |e|^(γ1−1), |ė|^(γ2−1)
        self._alpha_beta = np.concatenate([alpha, beta])
        self._exp_fal = np.concatenate([(1.0 - p.gamma2) * one, (p.a - 1.0) * one])      # fal(ė, 2−γ2), fal(s, a)
        with np.errstate(over="ignore", divide="ignore"):
            self._shape0 = 1.0 / (beta * p.gamma2)                                      # (βγ2)⁻¹
        if not np.all(np.isfinite(self._shape0)):  # a β inside (0, ∞) but so small that 1/(βγ2) overflows
            raise ParameterError(f"parameter 'adbsmc.beta' = {list(beta)}: 1/(beta·gamma2) overflows; "
                                 f"beta must be a normal positive number")
        self._shape1 = alpha * p.gamma1 / (beta * p.gamma2)                             # αγ1 (βγ2)⁻¹
        self._neg_c = -np.broadcast_to(p.c, (n,)).astype(float)
        self._B = np.zeros(3 * n)           # [e, ė, s]; [e, ė] and [ė, s] are contiguous views
        self._s = self._B[2 * n:]
        self._F = self._B[n:]
        self._set_error_buffer(self._B[:2 * n])
        self._E_flat = self._B[:2 * n]
        self._delta_vec = np.full(2 * n, float(p.delta))
        self._k = float(p.k)
        self._eps = tuple(float(x) for x in p.epsilon)
        self._A = np.zeros(2 * n)           # |e|^(γ1−1), |ė|^(γ2−1)
        self._S = np.zeros(2 * n)           # α sig^γ1(e), β sig^γ2(ė)
        self._AF = np.zeros(2 * n)
        self._fal = np.zeros(2 * n)         # fal(ė, 2−γ2, δ), fal(s, a, δ)
        self._U, self._v = np.zeros(n), np.zeros(n)
        self._coef, self._R = np.zeros(2 * n), np.zeros(2 * n)
        self._coef_de, self._coef_s = self._coef[:n], self._coef[n:]
        self._R_de, self._R_s = self._R[:n], self._R[n:]
        self._neg_shape1 = -self._shape1
        self._neg_sigma_c = self.reaching_sign * self._neg_c
        self._S_e, self._S_de = self._S[:n], self._S[n:]
        self._A_e = self._A[:n]
        self._fal_de, self._fal_s = self._fal[:n], self._fal[n:]
        self._tau = np.zeros(n)
        self._xi_none = np.zeros(n)         # ξ̂ without the observer
        self._dt_decay: tuple | None = None  # (dt, e^(−ε dt) as floats)
        self._diag = {"s": np.zeros(n), "h_hat": 0.0, "K_hat": np.zeros(3), "xi_hat": np.zeros(n)}

    def _initial_state(self):
        p = self.params
        return ADBSMCState(K_hat=np.array(p.K_hat0, dtype=float), observer=None)

    def _on_reset(self, t0, q0, dq0):
        if self.observer is not None:
            self.observer.reset(dq0)
            self.state.observer = self.observer.state

    def surface(self, e, de):
        """s (Eq. 20), element-wise, for any e, ė."""
        p = self.params
        return e + p.alpha * sig(e, p.gamma1) + p.beta * sig(de, p.gamma2)

    def _law(self, t, dt, M, nle, G):
        """Eqs. 20, 25–30 on stacked vectors: sig^γ(x) = x |x|^(γ−1), fal(x, a, δ) = x · max(|x|, δ)^(a−1)
        (both exact rewritings), so that e and ė, ė and s share each numpy call; every operand is a
        preallocated array or view (a Python float in a ufunc costs twice an array)."""
        st = self.state
        E, A, S, s = self._E_flat, self._A, self._S, self._s
        _abs(E, out=A)
        _power(A, self._exp_E, out=A)                 # |e|^(γ1−1), |ė|^(γ2−1)
        _multiply(E, A, out=S)
        S *= self._alpha_beta                         # α sig^γ1(e), β sig^γ2(ė)
        _add(self._e, self._S_e, out=s)
        s += self._S_de                               # Eq. 20
        norm_E = math.sqrt(E.dot(E))
        norm_s = math.sqrt(s.dot(s))
        K = st.K_hat
        k0, k1, k2 = K.tolist()
        if dt > 0.0:  # Eq. 27, exact for frozen input over dt: K+ = K e^{-eps dt} + (1 - e^{-eps dt}) u / eps
            if self._dt_decay is None or self._dt_decay[0] != dt:
                self._dt_decay = (dt, *np.exp(-self.params.epsilon * dt).tolist())
            _, d0, d1, d2 = self._dt_decay
            e0, e1, e2 = self._eps
            k0 = k0 * d0 + (1.0 - d0) * norm_s / e0
            k1 = k1 * d1 + (1.0 - d1) * (norm_s * norm_E) / e1
            k2 = k2 * d2 + (1.0 - d2) * (norm_s * norm_E ** 2) / e2
            K[0], K[1], K[2] = k0, k1, k2
        h_hat = k0 + k1 * norm_E + k2 * norm_E ** 2  # Eq. 26
        # observer, with the torque the plant received over the last period
        obs = self.observer
        if obs is not None:
            if st.observer is None:  # step() without reset(): the observer starts at this state
                st.observer = obs.state
            if obs.state is not st.observer:  # state restored from a copy
                obs.state = st.observer
            tau_applied = st.tau_last if st.tau_last is not None else (G if self.robot_adds_gravity else self._xi_none)
            xi_hat = obs.update_nle(dt, M, nle, self._dq, tau_applied, self._q)
            st.observer = obs.state
        else:
            xi_hat = self._xi_none
        F, AF, fal_ = self._F, self._AF, self._fal
        _abs(F, out=AF)
        _maximum(AF, self._delta_vec, out=AF)
        _power(AF, self._exp_fal, out=AF)
        _multiply(F, AF, out=fal_)                    # fal(ė, 2−γ2, δ), fal(s, a, δ)
        # v = q̈_d − shaping + σ τ_adp with shaping = (βγ2)⁻¹ (1 + αγ1 |e|^(γ1−1)) ⊙ fal(ė, 2−γ2, δ) and
        # τ_adp = −c s − (k + ĥ) fal(s, a, δ) (Eq. 25, fal for sig^n), σ = reaching_sign: one product of
        # the stacked coefficients [−(βγ2)⁻¹(1 + αγ1 |e|^(γ1−1)), −σ(k + ĥ)] with [fal(ė), fal(s)]
        Cf, R, v, U = self._coef, self._R, self._v, self._U
        coef_de = self._coef_de
        _multiply(self._A_e, self._neg_shape1, out=coef_de)
        coef_de -= self._shape0
        self._coef_s.fill(-self.reaching_sign * (self._k + h_hat))
        _multiply(Cf, fal_, out=R)
        _add(self._ddq_d, self._R_de, out=v)
        v += self._R_s
        _multiply(s, self._neg_sigma_c, out=U)
        v += U
        tau = M.dot(v, out=self._tau)                 # Eqs. 28-30: M (q̈_d − shaping + τ_adp) + C q̇ + G − ξ̂
        tau += nle
        tau -= xi_hat
        st.s = s  # an output, not memory: the state holds the step's own buffer (a copy() copies it)
        st.h_hat = h_hat
        d = self._diag  # the state's own arrays (rewritten in place by the next step)
        d["s"], d["h_hat"], d["K_hat"], d["xi_hat"] = st.s, h_hat, K, xi_hat
        return tau, d


# -- SMC (reconstructed) --------------------------------------------------------------------------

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


# -- AISMC (reconstructed) -------------------------------------------------------------------------

AISMC_SCHEMA = Schema(
    "aismc",
    (
        Param("K_D", float, [10.0, 10.0], "1/s", "derivative gain of the integral surface", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("K_P", float, [25.0, 25.0], "1/s²", "proportional gain of the integral surface", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("c", float, [10.0, 5.0], "1/s", "linear reaching gain (shared with ADBSMC's c)", lo=0.0, size=PER_JOINT),
        Param("phi", float, 0.01, "rad/s", "boundary layer φ (shared with ADBSMC's δ)", lo=0.0, lo_open=True),
        Param("gamma", float, [200.0, 200.0], "1/rad", "adaptation rate: dK̂/dt = γ |s| outside the dead zone", lo=0.0, size=PER_JOINT),
        Param("sigma", float, 0.0, "1/s", "leakage σ of the adaptive gain (0 = none)", lo=0.0),
        Param("dead_zone", float, 0.001, "rad/s", "no adaptation while |s| is below this", lo=0.0),
        Param("K0", float, [1.0, 1.0], "rad/s²", "initial switching gain K̂(0)", lo=0.0, size=PER_JOINT),
        Param("K_max", float, 500.0, "rad/s²", "upper bound of the adaptive gain (projection)", lo=0.0, lo_open=True),
    ),
)


@dataclass
class AISMCState(ControllerState):
    integral: np.ndarray | None = None  # ∫ e dt [rad·s]
    s0: np.ndarray | None = None        # ė(0) + K_D e(0)
    K_hat: np.ndarray | None = None


class AISMC(Controller):
    """Adaptive integral SMC (reconstructed; cf. Baek, Jin, Han, IEEE TIE 2016).

    .. math::
        s = \\dot e + K_D e + K_P \\int e\\,dt - (\\dot e(0) + K_D e(0)),\\qquad
        \\tau = M(\\ddot q_d - K_D \\dot e - K_P e - c\\,s - \\hat K \\odot \\mathrm{sat}(s/\\varphi)) + C\\dot q + G

        \\dot{\\hat K}_i = \\gamma_i |s_i| - \\sigma \\hat K_i \\text{ (outside the dead zone)}

    The integral surface starts at s(0) = 0 (no reaching phase).
    """

    name = "aismc"
    schema = AISMC_SCHEMA
    reconstructed = True

    def _initial_state(self):
        return AISMCState(K_hat=np.array(self.params.K0, float), integral=np.zeros(self.n))

    def __init__(self, model, params=None, robot_adds_gravity=False):
        super().__init__(model, params, robot_adds_gravity)
        self._diag = {"s": np.zeros(self.n), "K_hat": np.zeros(self.n)}

    def _law(self, t, dt, M, nle, G):
        p, st = self.params, self.state
        e, de = self._e, self._de
        if st.s0 is None:
            st.s0 = de + p.K_D * e
        st.integral = st.integral + e * dt  # right rectangle rule (the current e over the last period), O(dt)
        s = de + p.K_D * e + p.K_P * st.integral - st.s0
        if dt > 0.0:
            abs_s = np.abs(s)
            rate = p.gamma * abs_s
            rate[abs_s <= p.dead_zone] = 0.0  # no adaptation inside the dead zone
            rate -= p.sigma * st.K_hat
            st.K_hat = np.minimum(np.maximum(st.K_hat + dt * rate, 0.0), p.K_max)
        v = self._ddq_d - p.K_D * de - p.K_P * e - p.c * s - st.K_hat * _sat(s / p.phi)
        tau = M.dot(v)
        tau += nle
        d = self._diag
        d["s"][:] = s
        d["K_hat"][:] = st.K_hat
        return tau, d


# -- T2F-SFOSMC (reconstructed) --------------------------------------------------------------------

T2F_SCHEMA = Schema(
    "t2f_sfosmc",
    (
        Param("lambda1", float, [5.0, 5.0], "1/s", "surface gain λ1", lo=0.0, lo_open=True, size=PER_JOINT),
        Param("lambda2", float, [2.0, 2.0], "1/s^(1−μ)", "fractional surface gain λ2", lo=0.0, size=PER_JOINT),
        Param("mu", float, 0.5, "", "fractional order μ in (0, 1)", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        Param("memory", int, 300, "samples", "Grünwald–Letnikov memory length L", lo=1, hi=100000),
        Param("sample_dt", float, 0.001, "s", "sample period h of the Grünwald–Letnikov sum (the control period)",
              lo=1e-6, hi=1.0),
        Param("k_s", float, [10.0, 5.0], "1/s", "linear reaching gain (shared with ADBSMC's c)", lo=0.0, size=PER_JOINT),
        Param("phi", float, 0.01, "rad/s", "boundary layer φ (shared with ADBSMC's δ)", lo=0.0, lo_open=True),
        Param("K_levels", float, [2.0, 10.0, 40.0], "rad/s²", "consequents K_S, K_M, K_B of the three rules", lo=0.0, size=3),
        Param("s_centers", float, [0.0, 0.05, 0.2], "rad/s", "centres of the small, medium, big sets on |s|", lo=0.0, size=3),
        Param("sigma_lower", float, 0.03, "rad/s", "narrow width of the Gaussian sets (lower membership)", lo=0.0, lo_open=True),
        Param("sigma_upper", float, 0.06, "rad/s", "wide width of the Gaussian sets (upper membership)", lo=0.0, lo_open=True),
    ),
)


def gl_weights(mu: float, L: int) -> np.ndarray:
    """Grünwald–Letnikov weights w_0..w_L: w_0 = 1, w_j = w_{j−1} (1 − (μ+1)/j)."""
    w = np.empty(L + 1)
    w[0] = 1.0
    for j in range(1, L + 1):
        w[j] = w[j - 1] * (1.0 - (mu + 1.0) / j)
    return w


def it2_fuzzy_gain(x, centers, sig_lo, sig_hi, levels):
    """Interval type-2 fuzzy gain on x = |s| ≥ 0 (Nie–Tan type reduction).

    Three Gaussian sets with uncertain width (lower membership with ``sig_lo``, upper with
    ``sig_hi``); the 'big' set is a right shoulder (membership 1 beyond its centre).
    K = Σ K_j (f̲_j + f̄_j) / Σ (f̲_j + f̄_j).
    """
    x = np.asarray(x, float)[..., None]
    c = np.asarray(centers, float)
    d2 = (x - c) ** 2
    lo = np.exp(-d2 / (2.0 * sig_lo**2))
    hi = np.exp(-d2 / (2.0 * sig_hi**2))
    big = x[..., 0] >= c[2]
    lo[..., 2] = np.where(big, 1.0, lo[..., 2])
    hi[..., 2] = np.where(big, 1.0, hi[..., 2])
    f = lo + hi
    return (f @ np.asarray(levels, float)) / f.sum(axis=-1)


@dataclass
class T2FState(ControllerState):
    hist: np.ndarray | None = None   # (2(L+1), 2n): [e, ė] samples in a ring stored twice (see _law)
    head: int = 0                    # row of the newest sample
    filled: int = 0


class T2FSFOSMC(Controller):
    """Interval type-2 fuzzy fractional-order SMC (reconstructed standard form).

    .. math::
        s = \\dot e + \\lambda_1 e + \\lambda_2 D^{\\mu} e,\\qquad
        \\tau = M(\\ddot q_d - \\lambda_1 \\dot e - \\lambda_2 D^{\\mu}\\dot e - K(t)\\odot\\mathrm{sat}(s/\\varphi) - k_s s) + C\\dot q + G

    D^μ by Grünwald–Letnikov with memory L at the control period. The memory starts filled with the
    first sample (e and ė held constant before t0): with a zero history, GL at t0 is the
    Riemann–Liouville derivative of a jump, h^(−μ) e(t0) — a start-up torque spike of hundreds of N·m
    on the 2-DOF arm. (Subtracting e(t0), the Caputo form, would leave a constant that the finite
    memory turns into a permanent bias.) K(t) from an interval type-2 fuzzy system on |s|
    (:func:`it2_fuzzy_gain`).
    """

    name = "t2f_sfosmc"
    schema = T2F_SCHEMA
    reconstructed = True

    def __init__(self, model, params=None, robot_adds_gravity=False):
        super().__init__(model, params, robot_adds_gravity)
        p = self.params
        if not p.sigma_upper >= p.sigma_lower:
            raise ParameterError("parameter 't2f_sfosmc.sigma_upper' must be >= 't2f_sfosmc.sigma_lower'")
        self.w = gl_weights(p.mu, p.memory)
        self._w_rev = np.ascontiguousarray(self.w[::-1])  # oldest sample first
        self._h_mu = p.sample_dt ** (-p.mu)

    def _initial_state(self):
        return T2FState()

    def _law(self, t, dt, M, nle, G):
        p, st = self.params, self.state
        e, de, n = self._e, self._de, self.n
        L1 = len(self.w)
        if st.hist is None or st.filled == 0:  # prehistory: held at the first sample
            st.hist = np.empty((2 * L1, 2 * n))
            st.hist[:, :n], st.hist[:, n:] = e, de
            st.filled, st.head = L1, L1 - 1
        # ring buffer stored twice: rows head+1 .. head+L1 are the last L1 samples, oldest first
        st.head = (st.head + 1) % L1
        h = st.hist
        h[st.head, :n], h[st.head, n:] = e, de
        h[st.head + L1] = h[st.head]
        D = self._w_rev.dot(h[st.head + 1:st.head + 1 + L1])  # Σ_j w_j [e, ė](t_{k−j})
        D *= self._h_mu
        De, Dde = D[:n], D[n:]
        s = de + p.lambda1 * e + p.lambda2 * De
        K = it2_fuzzy_gain(np.abs(s), p.s_centers, p.sigma_lower, p.sigma_upper, p.K_levels)
        v = self._ddq_d - p.lambda1 * de - p.lambda2 * Dde - K * _sat(s / p.phi) - p.k_s * s
        tau = M.dot(v)
        tau += nle
        self._diag["s"], self._diag["K_fuzzy"] = s, K
        return tau, self._diag


# -- what a Franka user would pick --------------------------------------------------------------

IMPEDANCE_SCHEMA = Schema(
    "impedance",
    (
        Param("K", float, [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0], "N·m/rad", "joint stiffness (libfranka example)", lo=0.0, size=PER_JOINT),
        Param("D", float, [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0], "N·m·s/rad", "joint damping (libfranka example)", lo=0.0, size=PER_JOINT),
        Param("damp_relative", bool, False, "", "damp q̇ − q̇_d instead of q̇ (libfranka's example damps q̇)"),
    ),
)


class JointImpedance(Controller):
    """Joint impedance as in libfranka's example: τ = K (q_d − q) − D q̇ + C q̇ (+ G when the robot does not add it).

    With ``damp_relative`` the damping acts on q̇ − q̇_d (a tracking variant; off by default).
    """

    name = "impedance"
    schema = IMPEDANCE_SCHEMA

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

    def _law(self, t, dt, M, nle, G):
        p = self.params
        tau = p.K * self._e
        np.negative(tau, out=tau)     # K (q_d − q)
        tau -= p.D * self._de         # − D (q̇ − q̇_d)
        tau += nle
        return tau, self._diag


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
