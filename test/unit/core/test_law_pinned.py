"""ADBSMC's law pinned against hand-computed values (paper Eqs. 11–13, 20, 25–30).

Each expected value is computed here with plain ``math`` on Python floats — sig, fal, ‖E‖, the
exact solution of Eq. 27 and the implicit-Euler observer step written out from the equations, a 2×2
inverse by its closed form — never with the code's own helpers. The controller is only driven
through its public interface (``make_controller``, ``reset``, ``step``, ``set_applied_torque``, the
diagnostics dict), so these tests survive a rewrite of its internals for speed.

The plant model is a constant one (M symmetric positive definite and NOT diagonal, a constant C,
constant G), so that every term of the law is a number a reader can check by hand, and so that
X⁻¹M⁻¹ and M⁻¹X⁻¹ differ. Gains are chosen distinct per joint and away from 1 (γ1 ≠ γ2, |e| ≠ 1,
‖E‖ ≠ 1) so that swapping or dropping any term changes the result.

docs/testing.md lists the mutations of the law each test kills.
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.controllers import Reference, make_controller
from adbsmc_ros.core.models import RobotModel

# Round-off only: each expected value is a few dozen floating-point operations evaluated in another
# order than the code's (a faster implementation may reorder them again); relative 1e-12 is ~1e4 ulp,
# while every mutation below moves a result by 1e-3 relative or more.
RTOL = 1e-12
ATOL = 1e-12

M_ = [[2.0, 0.6], [0.6, 1.0]]     # kg·m², SPD, not diagonal
C_ = [[0.1, -0.2], [0.3, 0.05]]   # kg·m²/s, constant
G_ = [3.0, -1.5]                  # N·m

GAINS = {
    "alpha": [2.0, 3.0], "beta": [0.5, 0.8], "gamma1": 1.7, "gamma2": 1.3,
    "c": [4.0, 6.0], "k": 0.2, "a": 0.4, "delta": 0.05,
    "epsilon": [5.0, 7.0, 9.0], "K_hat0": [0.3, 0.2, 0.1],
    "observer": False, "X_inv": [40.0, 15.0],
}
REF = Reference(np.array([0.1, -0.2]), np.array([0.05, 0.1]), np.array([0.3, -0.4]))


class ConstModel(RobotModel):
    """M, C, G constant (SI units), 2 joints."""

    n = 2
    joint_names = ("j1", "j2")

    def mass_matrix(self, q):
        return np.array(M_)

    def coriolis(self, q, dq):
        return np.array(C_)

    def gravity(self, q):
        return np.array(G_)


# -- the equations, by hand --------------------------------------------------------------------------

def sgnpow(x, g):
    """sig^g(x) = |x|^g sign(x)."""
    return math.copysign(abs(x) ** g, x) if x != 0.0 else 0.0


def fal_hand(x, a, d):
    """Han's fal: |x|^a sign(x) outside [−δ, δ], x / δ^(1−a) inside."""
    return sgnpow(x, a) if abs(x) > d else x / d ** (1.0 - a)


def matvec(A, x):
    return [sum(A[i][j] * x[j] for j in range(len(x))) for i in range(len(A))]


def inv2(A):
    (a, b), (c, d) = A
    det = a * d - b * c
    return [[d / det, -b / det], [-c / det, a / det]]


def surface(g, e, de):
    """Eq. 20: s = e + α sig^γ1(e) + β sig^γ2(ė)."""
    return [e[i] + g["alpha"][i] * sgnpow(e[i], g["gamma1"]) + g["beta"][i] * sgnpow(de[i], g["gamma2"])
            for i in range(2)]


def norm(v):
    return math.sqrt(sum(x * x for x in v))


def law(g, e, de, K, xi_hat=(0.0, 0.0), dq=None):
    """Eqs. 25, 26, 28–30 (sign slip corrected): τ = M q̈_d + C q̇ + G − ξ̂ − M·shaping + M τ_adp."""
    s = surface(g, e, de)
    nE = norm(list(e) + list(de))
    h = K[0] + K[1] * nE + K[2] * nE ** 2                                       # Eq. 26
    tau_adp = [-g["c"][i] * s[i] - (g["k"] + h) * fal_hand(s[i], g["a"], g["delta"]) for i in range(2)]  # Eq. 25
    shaping = [(1.0 + g["alpha"][i] * g["gamma1"] * abs(e[i]) ** (g["gamma1"] - 1.0))
               * fal_hand(de[i], 2.0 - g["gamma2"], g["delta"]) / (g["beta"][i] * g["gamma2"]) for i in range(2)]
    v = [REF.ddq_d[i] - shaping[i] + tau_adp[i] for i in range(2)]
    Mv, Cdq = matvec(M_, v), matvec(C_, dq)
    tau = [Mv[i] + Cdq[i] + G_[i] - xi_hat[i] for i in range(2)]
    return tau, s, h


def K_exact(K, u, eps, dt):
    """Eq. 27 for an input u held over dt: dK/dt = u − εK ⇒ K(dt) = K e^{−ε dt} + (1 − e^{−ε dt}) u/ε."""
    return [K[i] * math.exp(-eps[i] * dt) + (1.0 - math.exp(-eps[i] * dt)) * u[i] / eps[i] for i in range(3)]


def state_of(e, de):
    q = np.array([REF.q_d[i] + e[i] for i in range(2)])
    dq = np.array([REF.dq_d[i] + de[i] for i in range(2)])
    return q, dq


def make(gains=None, robot_adds_gravity=False):
    g = dict(GAINS, **(gains or {}))
    return make_controller("adbsmc", ConstModel(), g, robot_adds_gravity=robot_adds_gravity), g


# States: (e, ė). OUTER has every |x| > δ (the power branches of fal); INNER puts ė and s inside the
# linear zone |x| ≤ δ of fal for both joints.
OUTER = ([0.2, -0.15], [0.3, -0.4])
INNER = ([0.01, -0.004], [0.02, 0.01])


# -- Eq. 20 and the torque of Eqs. 25, 28–30 at the first step (K̂ = K̂(0), ξ̂ = 0) ------------------------

@pytest.mark.parametrize("e,de", [OUTER, INNER], ids=["outer", "inner"])
def test_surface_eq20(e, de):
    ctrl, g = make()
    q, dq = state_of(e, de)
    ctrl.reset(0.0, q, dq)
    _, diag = ctrl.step(0.0, q, dq, REF)
    s_hand = surface(g, e, de)
    assert_allclose(diag["s"], s_hand, rtol=RTOL, atol=ATOL, err_msg="s (Eq. 20)")
    if (e, de) == INNER:  # the state really is in fal's linear zone, as intended
        assert all(abs(x) <= g["delta"] for x in s_hand + de)
    else:
        assert all(abs(x) > g["delta"] for x in s_hand + de)


@pytest.mark.parametrize("e,de", [OUTER, INNER], ids=["outer", "inner"])
@pytest.mark.parametrize("robot_adds_gravity", [False, True], ids=["G_in", "fci"])
def test_first_torque_eqs_25_28_30(e, de, robot_adds_gravity):
    """At the first step K̂ = K̂(0) (no time has passed) and ξ̂ = 0: τ is the shaping term, the reaching
    law with fal and the model terms only. With FCI (the robot adds gravity) the command is that minus G."""
    ctrl, g = make({"observer": True}, robot_adds_gravity)
    q, dq = state_of(e, de)
    ctrl.reset(0.0, q, dq)
    tau, diag = ctrl.step(0.0, q, dq, REF)
    tau_hand, _, h = law(g, e, de, g["K_hat0"], dq=list(dq))
    if robot_adds_gravity:
        tau_hand = [tau_hand[i] - G_[i] for i in range(2)]
    assert_allclose(diag["K_hat"], g["K_hat0"], rtol=0, atol=0, err_msg="K̂ moved without time passing")
    assert_allclose(diag["h_hat"], h, rtol=RTOL, err_msg="ĥ (Eq. 26)")
    assert_allclose(diag["xi_hat"], [0.0, 0.0], atol=ATOL, err_msg="ξ̂(0) must be 0")
    assert_allclose(tau, tau_hand, rtol=RTOL, atol=ATOL, err_msg="τ (Eqs. 25, 28–30)")


# -- Eqs. 26–27: the adaptive gains, integrated exactly --------------------------------------------

STATES = [OUTER, ([0.12, -0.1], [0.25, -0.3]), ([0.07, -0.02], [0.1, -0.2])]
TIMES = [0.0, 0.05, 0.08]  # s: long steps, so that exact and Euler integration differ by a lot


def test_adaptive_law_eqs_26_27_exact_integration():
    """K̂ integrates dK̂_i/dt = ‖s‖‖E‖^i − ε_i K̂_i over each period with the input of the state that
    ends it, exactly (the code's stated scheme): K̂⁺ = K̂ e^{−ε dt} + (1 − e^{−ε dt}) u/ε. Checked over
    three steps (so that each step starts from the previous K̂), with ĥ (Eq. 26) and the torque."""
    ctrl, g = make()
    K = list(g["K_hat0"])
    for k, ((e, de), t) in enumerate(zip(STATES, TIMES)):
        q, dq = state_of(e, de)
        if k == 0:
            ctrl.reset(0.0, q, dq)
        tau, diag = ctrl.step(t, q, dq, REF)
        if k > 0:
            s = surface(g, e, de)
            nE = norm(list(e) + list(de))
            u = [norm(s) * nE ** i for i in range(3)]
            K_euler = [K[i] + (t - TIMES[k - 1]) * (u[i] - g["epsilon"][i] * K[i]) for i in range(3)]
            K = K_exact(K, u, g["epsilon"], t - TIMES[k - 1])
            assert max(abs(K[i] - K_euler[i]) for i in range(3)) > 1e-3, "the check must tell exact from Euler"
        assert_allclose(diag["K_hat"], K, rtol=RTOL, atol=ATOL, err_msg=f"K̂ at step {k} (Eq. 27)")
        tau_hand, _, h = law(g, e, de, K, dq=list(dq))
        assert_allclose(diag["h_hat"], h, rtol=RTOL, err_msg=f"ĥ at step {k} (Eq. 26)")
        assert_allclose(tau, tau_hand, rtol=RTOL, atol=ATOL, err_msg=f"τ at step {k}")


def test_adaptive_gains_rise_with_the_error_and_decay_without():
    """Eq. 27's two limits: far off the surface K̂ rises above K̂(0) (the input dominates); on it
    (e = ė = 0 ⇒ s = 0, u = 0) K̂ decays as K̂(0) e^{−ε t}."""
    ctrl, g = make()
    q, dq = state_of([0.8, -0.9], [1.5, -2.0])  # ‖s‖ ≈ 6.2, ‖E‖ ≈ 2.8: u_i / ε_i ≈ 1.2, 2.4, 5.3 > K̂_i(0)
    ctrl.reset(0.0, q, dq)
    ctrl.step(0.0, q, dq, REF)
    _, diag = ctrl.step(0.5, q, dq, REF)
    assert np.all(diag["K_hat"] > np.array(g["K_hat0"]))
    ctrl, g = make()
    q, dq = state_of([0.0, 0.0], [0.0, 0.0])
    ctrl.reset(0.0, q, dq)
    ctrl.step(0.0, q, dq, REF)
    _, diag = ctrl.step(0.1, q, dq, REF)
    assert_allclose(diag["K_hat"], [g["K_hat0"][i] * math.exp(-g["epsilon"][i] * 0.1) for i in range(3)], rtol=RTOL)


# -- Eqs. 11–13: the observer, implicit Euler, with the torque actually applied --------------------------

def test_observer_eqs_11_13_implicit_euler():
    """ξ̂ = z + p, p = X⁻¹q̇, L = X⁻¹M⁻¹, ż = −Lz + L(Cq̇ + G − τ − p), z(0) = −p(q̇(0)) — one implicit-Euler
    step z⁺ = (I + dt L)⁻¹ (z + dt L r) with r at the new state and τ the torque the plant received:
    the command sent (set_applied_torque) plus G (FCI adds gravity). Then τ at that step uses ξ̂."""
    X = [40.0, 15.0]
    ctrl, g = make({"observer": True, "X_inv": X}, robot_adds_gravity=True)
    e0, de0 = OUTER
    q0, dq0 = state_of(e0, de0)
    ctrl.reset(0.0, q0, dq0)
    ctrl.step(0.0, q0, dq0, REF)
    sent = [1.25, -0.5]  # N·m, as if a rate limiter had changed the law's output
    ctrl.set_applied_torque(np.array(sent))
    e1, de1 = STATES[1]
    q1, dq1 = state_of(e1, de1)
    dt = 0.002
    tau, diag = ctrl.step(dt, q1, dq1, REF)

    z0 = [-X[i] * dq0[i] for i in range(2)]
    p = [X[i] * dq1[i] for i in range(2)]
    tau_applied = [sent[i] + G_[i] for i in range(2)]
    Cdq = matvec(C_, list(dq1))
    r = [Cdq[i] + G_[i] - tau_applied[i] - p[i] for i in range(2)]
    Minv = inv2(M_)
    L = [[X[i] * Minv[i][j] for j in range(2)] for i in range(2)]       # X⁻¹ M⁻¹: row i scaled by X⁻¹_i
    A = [[(1.0 if i == j else 0.0) + dt * L[i][j] for j in range(2)] for i in range(2)]
    Lr = matvec(L, r)
    z1 = matvec(inv2(A), [z0[i] + dt * Lr[i] for i in range(2)])
    xi_hand = [z1[i] + p[i] for i in range(2)]
    assert_allclose(diag["xi_hat"], xi_hand, rtol=RTOL, atol=ATOL, err_msg="ξ̂ (Eqs. 11–13, implicit Euler)")

    # power: the transposed gain M⁻¹X⁻¹ (columns scaled) gives another ξ̂
    L_t = [[Minv[i][j] * X[j] for j in range(2)] for i in range(2)]
    A_t = [[(1.0 if i == j else 0.0) + dt * L_t[i][j] for j in range(2)] for i in range(2)]
    Lr_t = matvec(L_t, r)
    z1_t = matvec(inv2(A_t), [z0[i] + dt * Lr_t[i] for i in range(2)])
    assert max(abs(z1_t[i] + p[i] - xi_hand[i]) for i in range(2)) > 1e-3

    # and the torque of that step: ξ̂ subtracted, K̂ advanced over dt, command without G (FCI)
    s = surface(g, e1, de1)
    nE = norm(list(e1) + list(de1))
    K = K_exact(g["K_hat0"], [norm(s) * nE ** i for i in range(3)], g["epsilon"], dt)
    tau_hand, _, _ = law(g, e1, de1, K, xi_hat=xi_hand, dq=list(dq1))
    assert_allclose(tau, [tau_hand[i] - G_[i] for i in range(2)], rtol=RTOL, atol=ATOL, err_msg="τ with ξ̂")


def test_observer_converges_to_a_constant_disturbance_at_rest():
    """A fixed point of Eqs. 11–13: an arm held at rest (q̇ = 0) with τ + ξ = G has ξ̂ → ξ at every step
    size (implicit Euler keeps the fixed point exact). L = X⁻¹M⁻¹ has eigenvalues ≈ 11.9 and 30.8 1/s, so
    after 200 steps of 0.01 s the slowest mode is down by (1 + 0.119)^−200 ≈ 2e-10: ξ̂ within 1e-9 of ξ."""
    X = [40.0, 15.0]
    ctrl, g = make({"observer": True, "X_inv": X})
    xi = [0.7, -0.4]
    q, _ = state_of([0.0, 0.0], [0.0, 0.0])
    dq = np.zeros(2)  # at rest
    ctrl.reset(0.0, q, dq)
    ctrl.step(0.0, q, dq, REF)
    for k in range(1, 201):
        ctrl.set_applied_torque(np.array([G_[i] - xi[i] for i in range(2)]))
        _, diag = ctrl.step(0.01 * k, q, dq, REF)
    assert_allclose(diag["xi_hat"], xi, atol=1e-9)


# -- bad input: a clear error at the interface (kills the validation mutants of the mutation run) ----------

def test_wrong_shapes_and_non_finite_inputs_are_rejected_by_name():
    from adbsmc_ros.core.observer import DisturbanceObserver
    from adbsmc_ros.core.params import ParameterError

    ctrl, _ = make()
    q, dq = state_of(*OUTER)
    ctrl.reset(0.0, q, dq)
    for bad_q in (np.zeros(3), np.zeros(1)):
        with pytest.raises(ValueError, match="q must have shape"):
            ctrl.step(0.0, bad_q, dq, REF)
    with pytest.raises(ValueError, match="dq is not finite"):
        ctrl.step(0.0, q, np.array([np.nan, 0.0]), REF)
    ctrl.step(0.6, q, dq, REF)
    with pytest.raises(ValueError, match="time went backwards"):
        ctrl.step(0.1, q, dq, REF)
    ctrl, _ = make()
    with pytest.raises(RuntimeError, match="before the first step"):
        ctrl.set_applied_torque(np.zeros(2))
    ctrl.step(0.0, q, dq, REF)
    for bad in (np.zeros(3), np.zeros(1), np.array([np.inf, 0.0])):
        with pytest.raises(ValueError, match="applied torque must be 2 finite values"):
            ctrl.set_applied_torque(bad)
    with pytest.raises(ParameterError, match="gamma1"):
        make({"gamma1": 1.3, "gamma2": 1.3})  # γ1 > γ2 is required (Eq. 20), equality too is rejected
    for X in ([40.0], [40.0, 15.0, 1.0], [40.0, np.nan], [40.0, 0.0], [40.0, -1.0]):
        with pytest.raises(ValueError, match="X_inv must be 2 finite values > 0"):
            DisturbanceObserver(ConstModel(), X)
    DisturbanceObserver(ConstModel(), [0.5, 1e-3])  # any gain > 0 is accepted


def test_sat_clips_to_the_unit_interval():
    """sat(x) = clip(x, −1, 1), the baselines' boundary layer (used as sat(s/φ))."""
    from adbsmc_ros.core.controllers import sat

    assert_allclose(sat(np.array([-3.0, -1.0, -0.25, 0.0, 0.5, 1.0, 2.0])), [-1.0, -1.0, -0.25, 0.0, 0.5, 1.0, 1.0],
                    rtol=0, atol=0)


@pytest.mark.parametrize("robot_adds_gravity", [False, True], ids=["full", "robot_adds_gravity"])
def test_a_torque_that_overflows_is_refused_and_not_taken_as_applied(robot_adds_gravity):
    """Finite inputs whose torque overflows (q̈_d = [1e308, 1e308]: (M q̈_d)_1 = 2.6e308 > the largest
    double, in any order of summation) are a FloatingPointError naming the non-finite torque, never an
    inf returned; the step leaves no applied torque and no time behind (the observer's next step must not
    integrate it). On either path (the numpy code's check and the kernel's)."""
    ctrl, _ = make({"observer": True}, robot_adds_gravity=robot_adds_gravity)
    q, dq = state_of(*OUTER)
    ctrl.reset(0.0, q, dq)
    huge = Reference(REF.q_d, REF.dq_d, np.array([1e308, 1e308]))
    with pytest.raises(FloatingPointError, match="non-finite torque"), np.errstate(over="ignore", invalid="ignore"):
        ctrl.step(0.0, q, dq, huge)
    assert ctrl.state.tau_last is None and ctrl.state.t_last is None
