"""Every controller tracks the 2-DOF reference without disturbance; helper functions; input checks."""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.controllers import CONTROLLERS, Reference, fal, it2_fuzzy_gain, gl_weights, make_controller
from adbsmc_ros.core.models import TwoLinkModel
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.references import PaperSinusoid
from sim_bridge.two_link_plant import TwoDofPlant

TWO_JOINT_GAINS = {  # gains for controllers whose defaults are the Panda's 7 joints
    "impedance": {"K": [600.0, 600.0], "D": [50.0, 50.0]},
    "impedance_ed": {"K": [600.0, 600.0], "D": [50.0, 50.0]},
}


def closed_loop(name, duration=6.0, q0=(1.0, 0.1), dq0=(0.0, 0.1), gravity_by_robot=False, params=None):
    m = TwoLinkModel()
    ctrl = make_controller(name, m, params if params is not None else TWO_JOINT_GAINS.get(name, {}),
                           robot_adds_gravity=gravity_by_robot)
    plant = TwoDofPlant(m, 0.001, 2)
    plant.reset(q0, dq0)
    ctrl.reset(0.0, np.array(q0), np.array(dq0))
    ref = PaperSinusoid()
    N = int(duration / 0.001)
    err = np.empty((N, 2))
    for k in range(N):
        t = k * 0.001
        r = ref(t)
        tau, _ = ctrl.step(t, plant.q, plant.dq, r)
        err[k] = plant.q - r.q_d
        plant.step(tau + (m.gravity(plant.q) if gravity_by_robot else 0.0))
    return err


# Settled bounds (t >= 4 s, exact model, no disturbance). Model-based laws cancel the dynamics, so
# what remains is the boundary-layer / discretisation residue: 1 mrad. Joint impedance is not
# model-based: with τ = K(q_d − q) − D q̇ + C q̇ (+G) the steady lag is e ≈ (D q̇_d + M q̈_d)/K;
# |q̇_d| <= π/12, |q̈_d| <= (π/12)², M11 <= 0.68 → 50·0.262/600 + 0.68·0.069/600 ≈ 0.022 rad; we
# allow 1.5× that. Damping the error rate instead (impedance_ed) leaves e ≈ M q̈_d / K ≤ 0.68·0.069/600
# ≈ 8e-5 rad (its slowest error pole, joint 2 with M22 ≈ 5: Re = −D/(2 M22) = −5 1/s, has decayed by e⁻²⁰
# at 4 s), so it gets the model-based laws' 1 mrad.
BOUNDS = {"adbsmc": 1e-3, "smc": 1e-3, "aismc": 1e-3, "t2f_sfosmc": 1e-3, "ctpd": 1e-3, "impedance": 0.033,
          "impedance_ed": 1e-3}


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_tracks_without_disturbance(name):
    err = closed_loop(name)
    settled = np.abs(err[4000:]).max()
    assert settled < BOUNDS[name], f"{name}: settled max |e| = {settled:.2e} rad"


def test_robot_adds_gravity_gives_the_same_loop():
    """Leaving G out of the command while the 'robot' adds it is the same closed loop."""
    a = closed_loop("adbsmc", duration=1.0)
    b = closed_loop("adbsmc", duration=1.0, gravity_by_robot=True)
    assert_allclose(a, b, atol=1e-9)


def test_fal_is_continuous_at_delta():
    for a in (0.1, 0.5, 0.99):
        for delta in (0.01, 0.3):
            inside = fal(np.array([delta * (1 - 1e-12), -delta * (1 - 1e-12)]), a, delta)
            outside = fal(np.array([delta * (1 + 1e-12), -delta * (1 + 1e-12)]), a, delta)
            assert_allclose(inside, outside, rtol=1e-9)
            assert_allclose(outside, [delta**a, -(delta**a)], rtol=1e-9)
    assert fal(np.array([0.0]), 0.1, 0.01)[0] == 0.0


def test_gl_weights_match_binomial_series():
    """w_j = (−1)^j C(μ, j): for μ = 1 the first difference (1, −1, 0, …)."""
    assert_allclose(gl_weights(1.0, 4), [1, -1, 0, 0, 0], atol=1e-15)
    mu = 0.5
    w = gl_weights(mu, 3)
    assert_allclose(w, [1, -mu, mu * (mu - 1) / 2, -mu * (mu - 1) * (mu - 2) / 6])


def test_fractional_derivative_of_a_ramp():
    """D^μ t = t^(1−μ)/Γ(2−μ): Grünwald–Letnikov over the full history reproduces it (O(h))."""
    from math import gamma

    mu, h, N = 0.5, 1e-3, 1000
    w = gl_weights(mu, N)
    t = np.arange(N + 1) * h
    x = t[::-1]  # newest first
    approx = h**-mu * (w @ x)
    assert_allclose(approx, t[-1] ** (1 - mu) / gamma(2 - mu), rtol=2e-3)


def test_it2_fuzzy_gain_is_monotone_between_levels():
    x = np.linspace(0, 0.5, 200)
    K = it2_fuzzy_gain(x, [0.0, 0.05, 0.2], 0.03, 0.06, [5.0, 30.0, 90.0])
    assert np.all(np.diff(K) >= -1e-12)
    assert 5.0 <= K.min() and K.max() <= 90.0
    assert_allclose(K[-1], 90.0)


@pytest.mark.parametrize(
    "name, params, match",
    [
        ("adbsmc", {"alpha": [18.0, -1.0]}, r"adbsmc.alpha\[1\].*out of range"),
        ("adbsmc", {"gamma2": 2.5}, r"adbsmc.gamma2.*\(1.0, 2.0\)"),
        ("adbsmc", {"gamma1": 1.05, "gamma2": 1.5}, r"gamma1.*must be > .*gamma2"),
        ("adbsmc", {"c": [1.0, 2.0, 3.0]}, r"adbsmc.c.*must have 2 values"),
        ("adbsmc", {"bogus": 1.0}, r"unknown parameter.*adbsmc.bogus"),
        ("smc", {"phi": 0.0}, r"smc.phi.*out of range"),
        ("aismc", {"K_D": "fast"}, r"aismc.K_D.*list"),
        ("t2f_sfosmc", {"mu": 1.0}, r"t2f_sfosmc.mu"),
        ("impedance", {}, r"impedance.K.*7 joints"),
    ],
)
def test_invalid_parameters_raise(name, params, match):
    with pytest.raises(ParameterError, match=match):
        make_controller(name, TwoLinkModel(), params)


def test_unknown_controller_raises():
    with pytest.raises(ParameterError, match="unknown controller 'pid'"):
        make_controller("pid", TwoLinkModel())


def test_bad_state_is_rejected_not_propagated():
    ctrl = make_controller("adbsmc", TwoLinkModel())
    ref = Reference(np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="q is not finite"):
        ctrl.step(0.0, np.array([np.nan, 0.0]), np.zeros(2), ref)
    with pytest.raises(ValueError, match="shape"):
        ctrl.step(0.0, np.zeros(3), np.zeros(2), ref)


def test_state_copy_and_restore_replays_exactly():
    m = TwoLinkModel()
    ctrl = make_controller("adbsmc", m)
    ref = PaperSinusoid()
    ctrl.reset(0.0, np.array([1.0, 0.1]), np.zeros(2))
    q, dq = np.array([1.0, 0.1]), np.zeros(2)
    for k in range(5):
        ctrl.step(k * 1e-3, q, dq, ref(k * 1e-3))
    saved = ctrl.state.copy()
    a, _ = ctrl.step(5e-3, q + 0.01, dq, ref(5e-3))
    ctrl.state = saved.copy()
    b, _ = ctrl.step(5e-3, q + 0.01, dq, ref(5e-3))
    assert np.array_equal(a, b)


def test_t2f_fractional_memory_starts_without_a_jump():
    """With the error held constant, the fractional term — and so s — is the same at every step from the
    first on: the Grünwald–Letnikov memory starts filled with the first sample, not with zeros (a
    zero history makes D^μ e jump by h^(−μ) e(t0) between the first steps)."""
    m = TwoLinkModel()
    ctrl = make_controller("t2f_sfosmc", m)
    q_d = np.array([0.0, 0.0])
    q = np.array([0.3, -0.2])
    ref = Reference(q_d, np.zeros(2), np.zeros(2))
    ctrl.reset(0.0, q, np.zeros(2))
    s = [ctrl.step(k * 1e-3, q, np.zeros(2), ref)[1]["s"] for k in range(5)]
    assert_allclose(s, [s[0]] * 5, rtol=1e-12)


def test_observer_starts_at_zero_without_reset():
    """ξ̂ starts at 0 whether or not reset() got the first velocity (no X⁻¹ q̇(0) kick)."""
    m = TwoLinkModel()
    ref = Reference(np.zeros(2), np.zeros(2), np.zeros(2))
    for how in ("no reset", "reset without state"):
        ctrl = make_controller("adbsmc", m)
        if how == "reset without state":
            ctrl.reset(0.0)
        _, diag = ctrl.step(0.0, np.zeros(2), np.array([1.0, 1.0]), ref)
        assert_allclose(diag["xi_hat"], 0.0, atol=1e-12, err_msg=how)
