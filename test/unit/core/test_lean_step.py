"""The lean control step against slow, textbook implementations of the same equations.

The controllers' ``step`` is written for speed (one input block, stacked in-place numpy, the observer's
implicit Euler through (M + dt X⁻¹)⁻¹ from Pinocchio's ``computeMinverse`` with armature, diagnostics in
reused buffers). Here each law is written again the plain way, straight from
``/work/shared/reference/CONTROL_LAWS.md`` (ADBSMC Eqs. 20, 25–30, the observer Eqs. 11–13 with
``np.linalg.solve``; M from ``crba``, C from ``computeCoriolisMatrix``, G from
``computeGeneralizedGravity``), and both are driven open loop with the same prescribed states, times
and applied torques for a few hundred steps.

Tolerance: the two differ only by floating-point evaluation order (fused vector operations, M v + nle
instead of M q̈_d + C q̇ + G − M a + M b, the observer's solve replaced by an algebraically equal
product). Each quantity is compared with ``REL`` relative to its largest magnitude over the run;
double round-off of a few dozen operations on O(1..100) values conditioned by M (cond ≈ 1e3 on the
Panda) stays well under it.
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.controllers import CONTROLLERS, Reference, make_controller
from adbsmc_ros.core.models import ScaledModel, TwoLinkModel
from adbsmc_ros.core.observer import DisturbanceObserver
from helpers.laws import trajectory

REL = 1e-12   # relative to each quantity's largest |value| over the run: round-off only
N_STEPS = 300


# -- slow references ---------------------------------------------------------------------------------

def sig(x, g):
    return np.abs(x) ** g * np.sign(x)


def fal(x, a, delta):
    return np.where(np.abs(x) > delta, np.abs(x) ** a * np.sign(x), x / delta ** (1.0 - a))


class SlowADBSMC:
    """ADBSMC and its observer exactly as CONTROL_LAWS.md writes them (no shortcut)."""

    def __init__(self, model, p, robot_adds_gravity):
        self.m, self.p, self.rag = model, p, robot_adds_gravity
        n = model.n
        self.bc = lambda v: np.broadcast_to(np.asarray(v, float), (n,))

    def reset(self, q0, dq0):
        p = self.p
        self.K = np.array(p.K_hat0, float)
        self.z = -np.asarray(p.X_inv) * dq0   # ξ̂(0) = 0
        self.t_last = None
        self.tau_applied = None

    def step(self, t, q, dq, ref):
        p, m, bc = self.p, self.m, self.bc
        alpha, beta, c = bc(p.alpha), bc(p.beta), bc(p.c)
        M = m.mass_matrix(q)
        C = m.coriolis(q, dq)
        G = m.gravity(q)
        dt = 0.0 if self.t_last is None else t - self.t_last
        e, de = q - ref.q_d, dq - ref.dq_d
        s = e + alpha * sig(e, p.gamma1) + beta * sig(de, p.gamma2)                  # Eq. 20
        nE = np.linalg.norm(np.concatenate([e, de]))
        if dt > 0.0:                                                                   # Eq. 27
            u = np.linalg.norm(s) * np.array([1.0, nE, nE * nE])
            eps = np.asarray(p.epsilon)
            self.K = self.K * np.exp(-eps * dt) + (1.0 - np.exp(-eps * dt)) * u / eps
        h = self.K[0] + self.K[1] * nE + self.K[2] * nE ** 2                           # Eq. 26
        X_inv = np.asarray(p.X_inv)
        pv = X_inv * dq
        if dt > 0.0:                                                                   # Eqs. 11-13, implicit Euler
            tau_a = self.tau_applied if self.tau_applied is not None else (G if self.rag else np.zeros(len(q)))
            L = np.diag(X_inv) @ np.linalg.inv(M)
            r = C @ dq + G - tau_a - pv
            self.z = np.linalg.solve(np.eye(len(q)) + dt * L, self.z + dt * L @ r)
        xi = self.z + pv
        tau_adp = -c * s - (p.k + h) * fal(s, p.a, p.delta)                           # Eq. 25
        shaping = (1.0 + alpha * p.gamma1 * np.abs(e) ** (p.gamma1 - 1.0)) * fal(de, 2.0 - p.gamma2, p.delta) \
            / (beta * p.gamma2)
        tau = M @ ref.ddq_d + C @ dq + G - xi - M @ shaping + M @ tau_adp              # Eqs. 28-30
        self.t_last = t
        self.G = G
        self.tau_applied = tau                 # until told otherwise
        cmd = tau - G if self.rag else tau
        return cmd, {"s": s, "h_hat": h, "K_hat": self.K.copy(), "xi_hat": xi}

    def set_applied_torque(self, sent):
        self.tau_applied = sent + self.G if self.rag else np.array(sent)


def slow_baseline(name, model, p, state, t, q, dq, ref):
    """τ (with G) of the baselines, from CONTROL_LAWS.md; ``state`` is a dict the law keeps."""
    n = model.n
    M, C, G = model.mass_matrix(q), model.coriolis(q, dq), model.gravity(q)
    bc = lambda v: np.broadcast_to(np.asarray(v, float), (n,))  # noqa: E731
    e, de = q - ref.q_d, dq - ref.dq_d
    sat = lambda x: np.clip(x, -1.0, 1.0)  # noqa: E731
    if name == "smc":
        s = de + bc(p.lam) * e
        return M @ (ref.ddq_d - bc(p.lam) * de - bc(p.c) * s - bc(p.K) * sat(s / p.phi)) + C @ dq + G
    if name == "ctpd":
        return M @ (ref.ddq_d - bc(p.Kd) * de - bc(p.Kp) * e) + C @ dq + G
    if name == "impedance":
        return bc(p.K) * (ref.q_d - q) - bc(p.D) * (de if p.damp_relative else dq) + C @ dq + G
    if name == "impedance_ed":  # CONTROL_LAWS.md's impedance, damping the error rate
        return bc(p.K) * (ref.q_d - q) - bc(p.D) * de + C @ dq + G
    if name == "aismc":
        dt = 0.0 if "t" not in state else t - state["t"]
        state["t"] = t
        if "s0" not in state:
            state["s0"], state["I"], state["K"] = de + bc(p.K_D) * e, np.zeros(n), np.array(bc(p.K0))
        state["I"] = state["I"] + e * dt
        s = de + bc(p.K_D) * e + bc(p.K_P) * state["I"] - state["s0"]
        if dt > 0.0:
            rate = np.where(np.abs(s) > p.dead_zone, bc(p.gamma) * np.abs(s), 0.0) - p.sigma * state["K"]
            state["K"] = np.clip(state["K"] + dt * rate, 0.0, p.K_max)
        return M @ (ref.ddq_d - bc(p.K_D) * de - bc(p.K_P) * e - bc(p.c) * s - state["K"] * sat(s / p.phi)) \
            + C @ dq + G
    if name == "t2f_sfosmc":
        L = p.memory
        if "hist" not in state:    # newest first, prehistory held at the first sample
            state["hist"] = [(e.copy(), de.copy())] * (L + 1)
            w = [1.0]
            for j in range(1, L + 1):
                w.append(w[-1] * (1.0 - (p.mu + 1.0) / j))
            state["w"] = w
        state["hist"] = [(e.copy(), de.copy())] + state["hist"][:L]
        De = sum(wj * h[0] for wj, h in zip(state["w"], state["hist"], strict=True)) * p.sample_dt ** (-p.mu)
        Dde = sum(wj * h[1] for wj, h in zip(state["w"], state["hist"], strict=True)) * p.sample_dt ** (-p.mu)
        s = de + bc(p.lambda1) * e + bc(p.lambda2) * De
        c_, x = np.asarray(p.s_centers), np.abs(s)[:, None]
        lo = np.exp(-(x - c_) ** 2 / (2 * p.sigma_lower ** 2))
        hi = np.exp(-(x - c_) ** 2 / (2 * p.sigma_upper ** 2))
        big = np.abs(s) >= c_[2]
        lo[big, 2], hi[big, 2] = 1.0, 1.0
        K = ((lo + hi) @ np.asarray(p.K_levels)) / (lo + hi).sum(axis=1)
        v = ref.ddq_d - bc(p.lambda1) * de - bc(p.lambda2) * Dde - K * sat(s / p.phi) - bc(p.k_s) * s
        return M @ v + C @ dq + G
    raise KeyError(name)


# -- drive both with the same inputs ----------------------------------------------------------------

def compare(name, lean, slow_step, slow_set, traj, clip):
    got, want = {}, {}
    for t, q, dq, ref in traj:
        tau, diag = lean.step(t, q, dq, ref)
        tau_ref, diag_ref = slow_step(t, q, dq, ref)
        got.setdefault("tau", []).append(tau.copy())
        want.setdefault("tau", []).append(tau_ref)
        for k, v in diag_ref.items():
            got.setdefault(k, []).append(np.array(diag[k], dtype=float))
            want.setdefault(k, []).append(np.asarray(v, dtype=float))
        sent = np.clip(tau, -clip, clip)            # a clamp the law does not know of
        lean.set_applied_torque(sent)
        slow_set(sent)
    for k in want:
        g, w = np.array(got[k]), np.array(want[k])
        scale = np.abs(w).max()
        assert scale > 0.0, f"{name}: {k} is identically zero: the comparison would prove nothing"
        assert_allclose(g, w, rtol=0, atol=REL * scale, err_msg=f"{name}: {k} (scale {scale:.3g})")
    return got


@pytest.mark.parametrize("robot_adds_gravity", [True, False])
@pytest.mark.parametrize("variable_dt", [False, True])
def test_adbsmc_lean_step_equals_the_textbook_equations_on_the_panda(panda_model, panda_setup, robot_adds_gravity,
                                                                     variable_dt):
    lean = make_controller("adbsmc", panda_model, panda_setup.gains["adbsmc"], robot_adds_gravity=robot_adds_gravity)
    slow = SlowADBSMC(panda_model, lean.params, robot_adds_gravity)
    traj = trajectory(panda_setup.reference, 7, N_STEPS, seed=3, variable_dt=variable_dt)
    _, q0, dq0, _ = traj[0]
    lean.reset(0.0, q0, dq0)
    slow.reset(q0, dq0)
    got = compare("adbsmc", lean, slow.step, slow.set_applied_torque, traj, clip=20.0)
    # the run must exercise the observer and both fal branches, else it would prove little
    assert np.abs(np.array(got["xi_hat"])).max() > 1e-3
    s = np.abs(np.array(got["s"]))
    assert (s < lean.params.delta).any() and (s > lean.params.delta).any()


def test_adbsmc_lean_step_on_the_2dof_model_and_a_scaled_model(paper_config):
    """The generic model path (no Pinocchio): TwoLinkModel and ScaledModel (the paper's M0 = s·M)."""
    _, gains = paper_config
    from adbsmc_ros.core.references import PaperSinusoid

    for model in (TwoLinkModel(), ScaledModel(TwoLinkModel(), 1.2)):
        lean = make_controller("adbsmc", model, gains["adbsmc"])
        slow = SlowADBSMC(model, lean.params, False)
        traj = trajectory(PaperSinusoid(), 2, N_STEPS, seed=5, variable_dt=True)
        lean.reset(0.0, traj[0][1], traj[0][2])
        slow.reset(traj[0][1], traj[0][2])
        compare(f"adbsmc on {type(model).__name__}", lean, slow.step, slow.set_applied_torque, traj, clip=50.0)


@pytest.mark.parametrize("name", [n for n in sorted(CONTROLLERS) if n != "adbsmc"])
def test_baseline_lean_step_equals_the_textbook_law(panda_model, panda_setup, name):
    lean = panda_setup.make_controller(name, panda_model)
    rag = lean.robot_adds_gravity
    state = {}

    def slow_step(t, q, dq, ref):
        tau = slow_baseline(name, panda_model, lean.params, state, t, q, dq, ref)
        return (tau - panda_model.gravity(q) if rag else tau), {}

    traj = trajectory(panda_setup.reference, 7, N_STEPS, seed=11, variable_dt=(name == "aismc"))
    lean.reset(0.0, traj[0][1], traj[0][2])
    compare(name, lean, slow_step, lambda sent: None, traj, clip=1e9)


def test_regularized_inverse_is_the_inverse_of_M_plus_c_diag(panda_model):
    """Pinocchio's computeMinverse with armature c·d is (M + c·diag d)⁻¹, also when c changes back and
    forth (the armature is rewritten), and the ScaledModel's is (f M + c D)⁻¹."""
    rng = np.random.default_rng(0)
    d = rng.uniform(1.0, 100.0, 7)
    W = panda_model.regularized_inverse(d)
    for c in (1e-3, 2e-3, 1e-3, 0.0, 5e-4):
        q = rng.uniform(-1.0, 1.0, 7)
        expected = np.linalg.inv(panda_model.mass_matrix(q) + c * np.diag(d))
        assert_allclose(W(q, c), expected, rtol=0, atol=REL * np.abs(expected).max(), err_msg=f"c={c}")
    two = TwoLinkModel()
    sc = ScaledModel(two, 1.2)
    Ws = sc.regularized_inverse([125.0, 212.77])
    q = np.array([0.3, -0.4])
    assert_allclose(Ws(q, 1e-3), np.linalg.inv(1.2 * two.mass_matrix(q) + 1e-3 * np.diag([125.0, 212.77])),
                    rtol=1e-13)


def test_observer_fast_and_generic_paths_agree(panda_model):
    """update(q=...) (computeMinverse with armature) equals update() without q (dense inverse)."""
    rng = np.random.default_rng(1)
    X_inv = rng.uniform(5.0, 80.0, 7)
    fast, slow = DisturbanceObserver(panda_model, X_inv), DisturbanceObserver(panda_model, X_inv)
    dq0 = rng.standard_normal(7)
    fast.reset(dq0)
    slow.reset(dq0)
    for _ in range(200):
        q, dq, tau = rng.uniform(-1, 1, 7), rng.standard_normal(7), 5.0 * rng.standard_normal(7)
        M, Cdq, G = panda_model.terms(q, dq)
        a = fast.update(1e-3, M, Cdq, G, dq, tau, q=q).copy()
        b = slow.update(1e-3, M, Cdq, G, dq, tau)
        assert_allclose(a, b, rtol=0, atol=REL * max(1.0, np.abs(b).max()))


def test_rejected_input_changes_no_state(panda_model, panda_setup):
    """A bad state (NaN, wrong shape, a broadcastable (1,) array) raises ValueError naming the input,
    and the controller's state is untouched: the next good step equals that of an undisturbed twin."""
    a = panda_setup.make_controller("adbsmc", panda_model)
    b = panda_setup.make_controller("adbsmc", panda_model)
    traj = trajectory(panda_setup.reference, 7, 5, seed=2, variable_dt=False)
    for c in (a, b):
        c.reset(0.0, traj[0][1], traj[0][2])
    for t, q, dq, ref in traj[:3]:
        a.step(t, q, dq, ref)
        b.step(t, q, dq, ref)
    t, q, dq, ref = traj[3]
    bad_q = q.copy()
    bad_q[2] = math.nan
    with pytest.raises(ValueError, match="q is not finite"):
        a.step(t, bad_q, dq, ref)
    with pytest.raises(ValueError, match=r"dq must have shape \(7,\)"):
        a.step(t, q, dq[:1], ref)
    with pytest.raises(ValueError, match="ddq_d is not finite"):
        a.step(t, q, dq, Reference(ref.q_d, ref.dq_d, np.full(7, np.inf)))
    with pytest.raises(ValueError, match=r"q_d must have shape \(7,\)"):
        a.step(t, q, dq, Reference(ref.q_d[:1], ref.dq_d, ref.ddq_d))
    ta, da = a.step(t, list(q), tuple(dq), ref)        # lists are fine
    tb, db = b.step(t, q, dq, ref)
    assert np.array_equal(ta, tb)
    for k in db:
        assert np.array_equal(np.asarray(da[k]), np.asarray(db[k])), k


def test_joint_sinusoid_equals_the_general_ramped_formula():
    """JointSinusoid's scalar-ramp / after-ramp branches against q_d = q0 + r y, q̇_d = ṙ y + r ẏ,
    q̈_d = r̈ y + 2 ṙ ẏ + r ÿ with the vector smoothstep, bit for bit after the ramp."""
    from adbsmc_ros.core.references import JointSinusoid, smoothstep5

    ref = JointSinusoid({"phase": [0.3, -1.0, 0.0, 0.5, 0.0, 2.0, 0.0],
                         "amplitude": [0.2, 0.2, 0.1, 0.0, 0.3, 0.0, 0.05]})
    for t in np.linspace(0.0, 3.0, 601):
        arg = ref.omega * t + ref.phi
        y = ref.A * (np.sin(arg) - np.sin(ref.phi))
        dy, ddy = ref.A * ref.omega * np.cos(arg), -ref.A * ref.omega * ref.omega * np.sin(arg)
        r, dr, ddr = smoothstep5(t / ref.ramp)
        dr, ddr = dr / ref.ramp, ddr / ref.ramp ** 2
        want = (ref.q0 + r * y, dr * y + r * dy, ddr * y + 2.0 * dr * dy + r * ddy)
        got = ref(t)
        for g, w, nm in zip((got.q_d, got.dq_d, got.ddq_d), want, ("q_d", "dq_d", "ddq_d"), strict=True):
            if t >= ref.ramp:
                assert np.array_equal(g, w), f"{nm} at t={t}"
            else:
                assert_allclose(g, w, rtol=0, atol=1e-15, err_msg=f"{nm} at t={t}")


def test_two_link_scalar_dynamics_equal_the_matrix_forms():
    m = TwoLinkModel()
    rng = np.random.default_rng(4)
    W = m.regularized_inverse([125.0, 212.77])
    for _ in range(50):
        q, dq = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        M, nle, G = m.dynamics(q, dq)
        assert_allclose(M, m.mass_matrix(q), rtol=1e-14)
        assert_allclose(G, m.gravity(q), rtol=1e-14, atol=1e-14)
        assert_allclose(nle, m.coriolis(q, dq) @ dq + m.gravity(q), rtol=1e-13, atol=1e-13)
        c = rng.uniform(0.0, 2e-3)
        assert_allclose(W(q, c), np.linalg.inv(m.mass_matrix(q) + c * np.diag([125.0, 212.77])), rtol=1e-13)
