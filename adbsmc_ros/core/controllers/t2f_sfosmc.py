"""Type-2 fuzzy fractional-order sliding-mode control (reconstructed; Grünwald-Letnikov
fractional derivative, interval type-2 fuzzy gain; docs/baselines.md).
"""
from __future__ import annotations

from dataclasses import dataclass
import numpy as np
from adbsmc_ros.core import compiled
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.controllers.base import Controller, ControllerState, _sat, per_joint
from adbsmc_ros.core.params import PER_JOINT, Param, Schema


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


#: the ``t2f_law`` kernel's constants, in the order of T2F_CONSTS (adbsmc_ros/core/csrc/law_t2f.h)
T2F_CONSTANTS = (("lambda1", "n"), ("lambda2", "n"), ("k_s", "n"), ("phi", 1), ("h_mu", 1), ("centres", 3),
                 ("sigma_lo", 1), ("sigma_hi", 1), ("levels", 3))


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
        self._init_compiled()

    def _compiled_setup(self):
        p, n = self.params, self.n
        self._consts = compiled.pack(
            T2F_CONSTANTS, n, lambda1=per_joint(p.lambda1, n), lambda2=per_joint(p.lambda2, n), k_s=per_joint(p.k_s, n),
            phi=float(p.phi), h_mu=float(self._h_mu), centres=np.asarray(p.s_centers, dtype=float),
            sigma_lo=float(p.sigma_lower), sigma_hi=float(p.sigma_upper), levels=np.asarray(p.K_levels, dtype=float))
        self._tau_full = np.zeros(n)
        self._s_buf, self._K_buf = np.zeros(n), np.zeros(n)

    def _law_compiled(self, t, dt, M, nle, G, out, tau_last):
        st, n = self.state, self.n
        L1 = len(self.w)
        if st.hist is None or st.filled == 0:  # prehistory: held at the first sample
            st.hist = np.empty((2 * L1, 2 * n))
            st.hist[:, :n], st.hist[:, n:] = self._e, self._de
            st.filled, st.head = L1, L1 - 1
        st.head = (st.head + 1) % L1
        ok = self._kern.t2f_law(self._X, self._E_flat, M, nle, G, self._consts, self._w_rev, st.hist, st.head, self._s_buf,
                                self._K_buf, self._tau_full, out, tau_last, self.robot_adds_gravity)
        self._diag["s"], self._diag["K_fuzzy"] = self._s_buf, self._K_buf
        return ok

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
