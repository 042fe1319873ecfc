"""Joint-space torque controllers behind one interface.

Every controller is built as ``make_controller(name, model, params, robot_adds_gravity=...)`` and used as

    ctrl.reset(t0, q0, dq0)
    tau, diag = ctrl.step(t, q, dq, ref)      # ref: Reference(q_d, dq_d, ddq_d)

``tau`` [N·m] is the command. With ``robot_adds_gravity`` (the Franka Control Interface), the robot
adds its own gravity torque, so the controller leaves its model's G(q) out of the command — and
adds it back where it needs the torque the plant really receives (the observer). ``diag`` is a dict of
named internals (``s``, ``h_hat``, ``K_hat``, ``xi_hat`` … as arrays). The internal state lives in
``ctrl.state``, a dataclass with ``copy()``; ``ctrl.state = saved`` restores it.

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
    """Base class: validation of inputs and the gravity convention; subclasses implement ``_law``."""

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
        self.state = self._initial_state()

    # subclasses
    def _initial_state(self):
        return ControllerState()

    def _law(self, t, dt, q, dq, ref, M, Cdq, G):  # pragma: no cover - interface
        """Return (tau_full, diag): tau_full includes G (the gravity convention is applied after)."""
        raise NotImplementedError

    # interface
    def reset(self, t0: float = 0.0, q0=None, dq0=None) -> None:
        """Clear the internal state; ``q0``, ``dq0`` are the first measured state (may be None)."""
        self.state = self._initial_state()
        self._on_reset(t0, None if q0 is None else np.asarray(q0, float), None if dq0 is None else np.asarray(dq0, float))

    def _on_reset(self, t0, q0, dq0):
        pass

    def step(self, t: float, q, dq, ref: Reference):
        """One control step at time ``t`` [s]; returns (tau [N·m], diagnostics dict)."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        for nm, v in (("q", q), ("dq", dq), ("q_d", ref.q_d), ("dq_d", ref.dq_d), ("ddq_d", ref.ddq_d)):
            v = np.asarray(v)
            if v.shape != (self.n,):
                raise ValueError(f"{self.name}: {nm} must have shape ({self.n},), got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"{self.name}: {nm} is not finite: {v}")
        st = self.state
        dt = 0.0 if st.t_last is None else float(t) - st.t_last
        if dt < 0.0:
            raise ValueError(f"{self.name}: time went backwards ({st.t_last} -> {t})")
        M, Cdq, G = self.model.terms(q, dq)
        tau_full, diag = self._law(float(t), dt, q, dq, ref, M, Cdq, G)
        tau = tau_full - G if self.robot_adds_gravity else tau_full
        if not np.all(np.isfinite(tau)):
            raise FloatingPointError(f"{self.name}: non-finite torque at t={t}: {tau}")
        st.t_last = float(t)
        st.tau_last = tau_full.copy()  # until told otherwise (set_applied_torque): its own output was applied
        st.G_last = G
        return tau, diag

    def set_applied_torque(self, tau_sent) -> None:
        """The command that really went out after the last :meth:`step` (after a smooth start, rate clip
        or clamp), in the convention of ``step``'s output (without G when the robot adds it). The
        observer then integrates with the torque the plant received instead of the law's output, so a
        clipped command is not mistaken for a disturbance."""
        st = self.state
        tau_sent = np.asarray(tau_sent, dtype=float)
        if st.G_last is None:
            raise RuntimeError(f"{self.name}: set_applied_torque() before the first step()")
        if tau_sent.shape != (self.n,) or not np.all(np.isfinite(tau_sent)):
            raise ValueError(f"{self.name}: applied torque must be {self.n} finite values, got {tau_sent}")
        st.tau_last = tau_sent + st.G_last if self.robot_adds_gravity else tau_sent.copy()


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

    def _initial_state(self):
        p = self.params
        return ADBSMCState(K_hat=np.array(p.K_hat0, dtype=float), observer=None)

    def _on_reset(self, t0, q0, dq0):
        if self.observer is not None:
            self.observer.reset(dq0)
            self.state.observer = self.observer.state

    def surface(self, e, de):
        p = self.params
        return e + p.alpha * sig(e, p.gamma1) + p.beta * sig(de, p.gamma2)

    def _law(self, t, dt, q, dq, ref, M, Cdq, G):
        p, st = self.params, self.state
        e = q - ref.q_d
        de = dq - ref.dq_d
        s = self.surface(e, de)
        norm_E = math.sqrt(float(e @ e + de @ de))
        norm_s = math.sqrt(float(s @ s))
        # Eq. 27, exact for frozen input over dt: K+ = K e^{-eps dt} + (1 - e^{-eps dt}) u / eps
        if dt > 0.0:
            u = norm_s * norm_E ** np.arange(3)
            decay = np.exp(-p.epsilon * dt)
            st.K_hat = st.K_hat * decay + (1.0 - decay) * u / p.epsilon
        h_hat = float(st.K_hat[0] + st.K_hat[1] * norm_E + st.K_hat[2] * norm_E**2)  # Eq. 26
        # observer, with the torque the plant received over the last period
        if self.observer is not None:
            if st.observer is None:  # step() without reset(): the observer starts at this state
                st.observer = self.observer.state
            if self.observer.state is not st.observer:  # state restored from a copy
                self.observer.state = st.observer
            tau_applied = st.tau_last if st.tau_last is not None else (G if self.robot_adds_gravity else np.zeros(self.n))
            xi_hat = self.observer.update(dt, M, Cdq, G, dq, tau_applied)
            st.observer = self.observer.state
        else:
            xi_hat = np.zeros(self.n)
        tau_adp = -p.c * s - (p.k + h_hat) * fal(s, p.a, p.delta)  # Eq. 25 (fal for sig^n)
        shaping = (1.0 + p.alpha * p.gamma1 * np.abs(e) ** (p.gamma1 - 1.0)) * fal(de, 2.0 - p.gamma2, p.delta) / (p.beta * p.gamma2)
        tau = M @ ref.ddq_d + Cdq + G - xi_hat - M @ shaping + self.reaching_sign * (M @ tau_adp)
        st.s, st.h_hat = s, h_hat
        return tau, {"s": s, "h_hat": h_hat, "K_hat": st.K_hat.copy(), "xi_hat": xi_hat.copy()}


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

    def _law(self, t, dt, q, dq, ref, M, Cdq, G):
        p = self.params
        e, de = q - ref.q_d, dq - ref.dq_d
        s = de + p.lam * e
        v = ref.ddq_d - p.lam * de - p.c * s - p.K * sat(s / p.phi)
        return M @ v + Cdq + G, {"s": s}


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

    def _law(self, t, dt, q, dq, ref, M, Cdq, G):
        p, st = self.params, self.state
        e, de = q - ref.q_d, dq - ref.dq_d
        if st.s0 is None:
            st.s0 = de + p.K_D * e
        st.integral = st.integral + e * dt  # right rectangle rule (the current e over the last period), O(dt)
        s = de + p.K_D * e + p.K_P * st.integral - st.s0
        if dt > 0.0:
            active = np.abs(s) > p.dead_zone
            st.K_hat = np.clip(st.K_hat + dt * (np.where(active, p.gamma * np.abs(s), 0.0) - p.sigma * st.K_hat), 0.0, p.K_max)
        v = ref.ddq_d - p.K_D * de - p.K_P * e - p.c * s - st.K_hat * sat(s / p.phi)
        return M @ v + Cdq + G, {"s": s, "K_hat": st.K_hat.copy()}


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
    e_hist: np.ndarray | None = None   # (L+1, n), newest first
    de_hist: np.ndarray | None = None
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

    def _initial_state(self):
        L = self.params.memory
        return T2FState(e_hist=np.zeros((L + 1, self.n)), de_hist=np.zeros((L + 1, self.n)))

    def _frac(self, hist, filled, h):
        m = min(filled, len(self.w))
        return h ** (-self.params.mu) * (self.w[:m] @ hist[:m])

    def _law(self, t, dt, q, dq, ref, M, Cdq, G):
        p, st = self.params, self.state
        e, de = q - ref.q_d, dq - ref.dq_d
        if st.filled == 0:  # prehistory: held at the first sample
            st.e_hist[:], st.de_hist[:] = e, de
            st.filled = len(self.w)
        st.e_hist = np.roll(st.e_hist, 1, axis=0)
        st.de_hist = np.roll(st.de_hist, 1, axis=0)
        st.e_hist[0], st.de_hist[0] = e, de
        De = self._frac(st.e_hist, st.filled, p.sample_dt)
        Dde = self._frac(st.de_hist, st.filled, p.sample_dt)
        s = de + p.lambda1 * e + p.lambda2 * De
        K = it2_fuzzy_gain(np.abs(s), p.s_centers, p.sigma_lower, p.sigma_upper, p.K_levels)
        v = ref.ddq_d - p.lambda1 * de - p.lambda2 * Dde - K * sat(s / p.phi) - p.k_s * s
        return M @ v + Cdq + G, {"s": s, "K_fuzzy": K}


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

    def _law(self, t, dt, q, dq, ref, M, Cdq, G):
        p = self.params
        dv = dq - ref.dq_d if p.damp_relative else dq
        return p.K * (ref.q_d - q) - p.D * dv + Cdq + G, {}


IMPEDANCE_ED_SCHEMA = Schema("impedance_ed", IMPEDANCE_SCHEMA.params[:2])


class JointImpedanceErrorDamping(JointImpedance):
    """Joint impedance damping the error rate: τ = K (q_d − q) − D (q̇ − q̇_d) + C q̇ (+ G), libfranka's
    example gains (the same law as ``impedance`` with ``damp_relative``; its own name so that tables
    and campaigns carry both forms side by side)."""

    name = "impedance_ed"
    schema = IMPEDANCE_ED_SCHEMA

    def _law(self, t, dt, q, dq, ref, M, Cdq, G):
        p = self.params
        return p.K * (ref.q_d - q) - p.D * (dq - ref.dq_d) + Cdq + G, {}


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

    def _law(self, t, dt, q, dq, ref, M, Cdq, G):
        p = self.params
        e, de = q - ref.q_d, dq - ref.dq_d
        return M @ (ref.ddq_d - p.Kd * de - p.Kp * e) + Cdq + G, {}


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
