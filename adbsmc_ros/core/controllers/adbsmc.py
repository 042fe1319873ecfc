"""ADBSMC (the paper's Eqs. 20, 25-30) with the nonlinear disturbance observer (Eqs. 11-13).
The printed sign of the adaptive term is corrected (docs/paper_gaps.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
import numpy as np
from adbsmc_ros.core import compiled
from adbsmc_ros.core.observer import DisturbanceObserver, ObserverState
from adbsmc_ros.core.params import PER_JOINT, Param, ParameterError, Schema
from adbsmc_ros.core.controllers.base import Controller, ControllerState, _abs, _add, _maximum, _multiply, _power, sig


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

#: the ``adbsmc_law`` kernel's constants, in the order of ADBSMC_CONSTS (adbsmc_ros/core/csrc/law_adbsmc.h)
ADBSMC_CONSTANTS = (
    ("exp_E", "2n"), ("alpha_beta", "2n"), ("exp_fal", "2n"), ("neg_shape1", "n"), ("shape0", "n"),
    ("neg_sigma_c", "n"), ("delta", "2n"), ("k", 1), ("sigma", 1), ("eps", 3), ("X_inv", "n"),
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

    @staticmethod
    def _sync_observer(obs, st) -> None:
        """The observer works on the controller state's observer state: adopted when the state has none
        (step() without reset()), restored when the state was restored from a copy."""
        if st.observer is None:
            st.observer = obs.state
        if obs.state is not st.observer:
            obs.state = st.observer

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
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            self._shape1 = alpha * p.gamma1 / (beta * p.gamma2)                         # αγ1 (βγ2)⁻¹
        if not np.all(np.isfinite(self._shape1)):  # e.g. a subnormal β: 1/(βγ2) finite, αγ1/(βγ2) not
            raise ParameterError(f"parameters 'adbsmc.alpha' = {alpha.tolist()}, 'adbsmc.beta' = {beta.tolist()}: "
                                 f"alpha·gamma1/(beta·gamma2) overflows; beta must be a normal positive number")
        self._neg_c = -np.broadcast_to(p.c, (n,)).astype(float)
        self._e_de_s = np.zeros(3 * n)      # [e, ė, s]; [e, ė] and [ė, s] are contiguous views
        self._s = self._e_de_s[2 * n:]
        self._de_s = self._e_de_s[n:]
        self._set_error_buffer(self._e_de_s[:2 * n])
        self._E_flat = self._e_de_s[:2 * n]
        self._delta_vec = np.full(2 * n, float(p.delta))
        self._k = float(p.k)
        self._eps = tuple(float(x) for x in p.epsilon)
        self._abs_pow = np.zeros(2 * n)     # |e|^(γ1−1), |ė|^(γ2−1)
        self._sig = np.zeros(2 * n)         # α sig^γ1(e), β sig^γ2(ė)
        self._fal_pow = np.zeros(2 * n)     # max(|ė|, δ)^(1−γ2), max(|s|, δ)^(a−1)
        self._fal = np.zeros(2 * n)         # fal(ė, 2−γ2, δ), fal(s, a, δ)
        self._reach_lin, self._v = np.zeros(n), np.zeros(n)  # −σ c s; q̈_d − shaping + σ τ_adp
        self._coef, self._fal_terms = np.zeros(2 * n), np.zeros(2 * n)  # the fal terms' coefficients, their products
        self._coef_de, self._coef_s = self._coef[:n], self._coef[n:]
        self._fal_terms_de, self._fal_terms_s = self._fal_terms[:n], self._fal_terms[n:]
        self._neg_shape1 = -self._shape1
        self._neg_sigma_c = self.reaching_sign * self._neg_c
        self._sig_e, self._sig_de = self._sig[:n], self._sig[n:]
        self._abs_pow_e = self._abs_pow[:n]
        self._fal_de, self._fal_s = self._fal[:n], self._fal[n:]
        self._tau = np.zeros(n)
        self._xi_none = np.zeros(n)         # ξ̂ without the observer
        self._dt_decay: tuple | None = None  # (dt, e^(−ε dt) as floats)
        self._diag = {"s": np.zeros(n), "h_hat": 0.0, "K_hat": np.zeros(3), "xi_hat": np.zeros(n)}
        self._init_compiled()

    def _initial_state(self):
        p = self.params
        return ADBSMCState(K_hat=np.array(p.K_hat0, dtype=float), observer=None)

    def _on_reset(self, t0, q0, dq0):
        if self.observer is not None:
            self.observer.reset(dq0)
            self.state.observer = self.observer.state

    def _compiled_setup(self):
        """The ``adbsmc_law`` kernel's constants, laid out by :data:`ADBSMC_CONSTANTS`, and its work buffer."""
        p, n = self.params, self.n
        self._consts = compiled.pack(
            ADBSMC_CONSTANTS, n, exp_E=self._exp_E, alpha_beta=self._alpha_beta, exp_fal=self._exp_fal,
            neg_shape1=self._neg_shape1, shape0=self._shape0, neg_sigma_c=self._neg_sigma_c, delta=self._delta_vec,
            k=self._k, sigma=self.reaching_sign, eps=self._eps,
            X_inv=np.broadcast_to(np.asarray(p.X_inv, dtype=float), (n,)))
        self._work = np.zeros(6 * n)  # |E|^(γ−1), α sig^γ1(e) β sig^γ2(ė), fal(ė) fal(s)

    def _law_compiled(self, t, dt, M, nle, G, out, tau_last):
        """:meth:`_law` through the ``adbsmc_law`` kernel (the observer in the kernel: (M + dt X⁻¹) w = z − r
        by Cholesky instead of the model's (M + dt X⁻¹)⁻¹)."""
        st = self.state
        if dt > 0.0:
            if self._dt_decay is None or self._dt_decay[0] != dt:
                self._dt_decay = (dt, *np.exp(-self.params.epsilon * dt).tolist())
            _, d0, d1, d2 = self._dt_decay
        else:
            d0 = d1 = d2 = 0.0
        obs = self.observer
        if obs is not None:
            self._sync_observer(obs, st)
            if not obs.state.started:
                obs.reset(self._dq)
                st.observer = obs.state
                mode = 2
            else:
                mode = 1
            ost = obs.state
            z, xi = ost.z, ost.xi_hat
        else:
            mode, z, xi = 0, self._xi_none, self._xi_none
        tau_applied = st.tau_last if st.tau_last is not None else (G if self.robot_adds_gravity else self._xi_none)
        h_hat, ok = self._kern.adbsmc_law(self._X, self._e_de_s, self._work, M, nle, G, self._consts, st.K_hat, z,
                                          xi, tau_applied, self._tau, out, tau_last, dt, mode,
                                          self.robot_adds_gravity, d0, d1, d2)
        st.s = self._s
        st.h_hat = h_hat
        d = self._diag
        d["s"], d["h_hat"], d["K_hat"], d["xi_hat"] = st.s, h_hat, st.K_hat, xi
        return ok

    def surface(self, e, de):
        """s (Eq. 20), element-wise, for any e, ė."""
        p = self.params
        return e + p.alpha * sig(e, p.gamma1) + p.beta * sig(de, p.gamma2)

    def _law(self, t, dt, M, nle, G):
        """Eqs. 20, 25–30 on stacked vectors: sig^γ(x) = x |x|^(γ−1), fal(x, a, δ) = x · max(|x|, δ)^(a−1)
        (both exact rewritings), so that e and ė, ė and s share each numpy call; every operand is a
        preallocated array or view (a Python float in a ufunc costs twice an array)."""
        st = self.state
        E, abs_pow, sig, s = self._E_flat, self._abs_pow, self._sig, self._s
        _abs(E, out=abs_pow)
        _power(abs_pow, self._exp_E, out=abs_pow)     # |e|^(γ1−1), |ė|^(γ2−1)
        _multiply(E, abs_pow, out=sig)
        sig *= self._alpha_beta                       # α sig^γ1(e), β sig^γ2(ė)
        _add(self._e, self._sig_e, out=s)
        s += self._sig_de                               # Eq. 20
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
            self._sync_observer(obs, st)
            tau_applied = st.tau_last if st.tau_last is not None else (G if self.robot_adds_gravity else self._xi_none)
            xi_hat = obs.update_nle(dt, M, nle, self._dq, tau_applied, self._q)
            st.observer = obs.state
        else:
            xi_hat = self._xi_none
        de_s, fal_pow, fal_ = self._de_s, self._fal_pow, self._fal
        _abs(de_s, out=fal_pow)
        _maximum(fal_pow, self._delta_vec, out=fal_pow)
        _power(fal_pow, self._exp_fal, out=fal_pow)   # max(|[ė, s]|, δ)^[1−γ2, a−1]
        _multiply(de_s, fal_pow, out=fal_)            # fal(ė, 2−γ2, δ), fal(s, a, δ)
        # v = q̈_d − shaping + σ τ_adp with shaping = (βγ2)⁻¹ (1 + αγ1 |e|^(γ1−1)) ⊙ fal(ė, 2−γ2, δ) and
        # τ_adp = −c s − (k + ĥ) fal(s, a, δ) (Eq. 25, fal for sig^n), σ = reaching_sign: one product of
        # the stacked coefficients [−(βγ2)⁻¹(1 + αγ1 |e|^(γ1−1)), −σ(k + ĥ)] with [fal(ė), fal(s)]
        coef, fal_terms, v, reach_lin = self._coef, self._fal_terms, self._v, self._reach_lin
        coef_de = self._coef_de
        _multiply(self._abs_pow_e, self._neg_shape1, out=coef_de)
        coef_de -= self._shape0
        self._coef_s.fill(-self.reaching_sign * (self._k + h_hat))
        _multiply(coef, fal_, out=fal_terms)
        _add(self._ddq_d, self._fal_terms_de, out=v)
        v += self._fal_terms_s
        _multiply(s, self._neg_sigma_c, out=reach_lin)  # −σ c s
        v += reach_lin
        tau = M.dot(v, out=self._tau)                 # Eqs. 28-30: M (q̈_d − shaping + τ_adp) + C q̇ + G − ξ̂
        tau += nle
        tau -= xi_hat
        st.s = s  # an output, not memory: the state holds the step's own buffer (a copy() copies it)
        st.h_hat = h_hat
        d = self._diag  # the state's own arrays (rewritten in place by the next step)
        d["s"], d["h_hat"], d["K_hat"], d["xi_hat"] = st.s, h_hat, K, xi_hat
        return tau, d
