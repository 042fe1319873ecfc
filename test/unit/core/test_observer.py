"""The nonlinear disturbance observer against the analytic first-order response."""
import numpy as np
from numpy.testing import assert_allclose

from adbsmc_ros.core.controllers import make_controller
from adbsmc_ros.core.models import TwoLinkModel
from adbsmc_ros.core.observer import DisturbanceObserver
from adbsmc_ros.core.references import PaperSinusoid
from sim_bridge.two_link_plant import TwoDofPlant


def test_constant_disturbance_on_a_resting_arm_follows_first_order_response():
    """Arm at rest in equilibrium (τ + ξ0 = G, q̇ = 0): the observer obeys dξ̂/dt = L (ξ0 − ξ̂), so
    ξ̂(t) = (I − exp(−L t)) ξ0 with L = X⁻¹ M(q)⁻¹ constant. Implicit Euler at step dt differs from
    the exponential by at most ~λ_max dt / (2e) of |ξ0| per mode (first-order method); we allow
    λ_max·dt."""
    m = TwoLinkModel()
    X_inv = np.array([125.0, 212.77])  # Table 1: 1/ρ̄
    obs = DisturbanceObserver(m, X_inv)
    q, dq = np.array([0.4, -0.7]), np.zeros(2)
    xi0 = np.array([3.0, -1.5])
    M, Cdq, G = m.terms(q, dq)
    tau = G - xi0
    dt = 2e-4
    L = np.diag(X_inv) @ np.linalg.inv(M)
    lam, V = np.linalg.eig(L)
    lam, V = lam.real, V.real
    obs.reset(dq)
    tol = lam.max() * dt * np.abs(xi0).max()
    for k in range(1, 2001):
        xi_hat = obs.update(dt, M, Cdq, G, dq, tau)
        t = k * dt
        expected = xi0 - V @ np.diag(np.exp(-lam * t)) @ np.linalg.solve(V, xi0)
        assert_allclose(xi_hat, expected, atol=tol, err_msg=f"t={t}")
    assert_allclose(xi_hat, xi0, rtol=1e-6)  # 0.4 s ≫ 1/λ_min (~1/40 s)


def test_bandwidth_is_the_eigenvalues_of_L():
    m = TwoLinkModel()
    obs = DisturbanceObserver(m, [125.0, 212.77])
    M = m.mass_matrix(np.array([0.0, 0.0]))
    lam = obs.bandwidth(M)
    # L = X^-1 M^-1 is similar to a symmetric positive definite matrix: real positive eigenvalues
    assert np.all(lam > 0)
    assert_allclose(np.prod(lam), np.prod([125.0, 212.77]) / np.linalg.det(M), rtol=1e-12)


def run_moving_arm(xi0, torque_limit=None, tell_applied=True, duration=1.5):
    """ADBSMC on the 2-DOF plant (exact model) following the paper's moving reference, constant ξ0;
    the plant receives the command clipped to ±torque_limit (a saturation the law does not know of)."""
    m = TwoLinkModel()
    ctrl = make_controller("adbsmc", m, {})
    plant = TwoDofPlant(m, 0.001, 4)
    ref = PaperSinusoid()
    q0 = ref(0.0).q_d + np.array([0.05, -0.05])
    plant.reset(q0, np.zeros(2))
    ctrl.reset(0.0, q0, np.zeros(2))
    for k in range(int(duration / 0.001)):
        t = k * 0.001
        tau, diag = ctrl.step(t, plant.q, plant.dq, ref(t))
        sent = tau if torque_limit is None else np.clip(tau, -torque_limit, torque_limit)
        if tell_applied:
            ctrl.set_applied_torque(sent)
        plant.step(sent + xi0)
    return diag["xi_hat"], plant


def test_observer_tracks_constant_disturbance_on_a_moving_arm():
    """dξ̂/dt = L(q)(ξ − ξ̂) holds on a moving arm too: ξ̂ → ξ0. After 1.5 s (≥ 35 time constants of
    the slowest observer mode) to 1 % of |ξ0|; the residual is the implicit-Euler lag of a moving L(q)."""
    xi0 = np.array([4.0, 2.0])
    xi_hat, plant = run_moving_arm(xi0)
    assert np.abs(plant.dq).max() > 0.1, "the arm must be moving"
    assert_allclose(xi_hat, xi0, atol=0.01 * np.abs(xi0).max())


def test_observer_uses_the_torque_actually_applied():
    """With the command clipped before the plant, the observer still converges to ξ0 when told what was
    applied (set_applied_torque); assuming its own output was applied, it takes the clipped part for a
    disturbance and winds up. The limit (3 N·m) is below what holding the arm against gravity and
    ξ0 = [4, 2] N·m takes, so the plant stays saturated (the arm falls away from the reference)."""
    xi0 = np.array([4.0, 2.0])
    told, _ = run_moving_arm(xi0, torque_limit=3.0, tell_applied=True)
    assert_allclose(told, xi0, atol=0.01 * np.abs(xi0).max())
    untold, _ = run_moving_arm(xi0, torque_limit=3.0, tell_applied=False)
    assert np.abs(untold - xi0).max() > 0.5, "the check must be able to fail: the clip must matter"
