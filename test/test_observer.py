"""The nonlinear disturbance observer against the analytic first-order response."""
import numpy as np
from numpy.testing import assert_allclose

from adbsmc_ros.core.controllers import Reference, make_controller
from adbsmc_ros.core.models import TwoLinkModel
from adbsmc_ros.core.observer import DisturbanceObserver
from sim_bridge.two_dof import TwoDofPlant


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


def test_observer_tracks_constant_disturbance_on_a_moving_arm():
    """Closed loop on the 2-DOF plant (exact model) with a constant ξ0: ADBSMC's ξ̂ converges to ξ0.
    Within 1 s (≥ 25 time constants of the slowest observer mode at this pose) to 1 % of |ξ0|;
    the residual is driven by ξ0's effect through q̈ and the moving L(q)."""
    m = TwoLinkModel()
    xi0 = np.array([4.0, 2.0])
    ctrl = make_controller("adbsmc", m, {})
    plant = TwoDofPlant(m, 0.001, 4)
    q0 = np.array([0.1, 0.2])
    plant.reset(q0, np.zeros(2))
    ctrl.reset(0.0, q0, np.zeros(2))
    ref = Reference(q0, np.zeros(2), np.zeros(2))
    for k in range(1000):
        tau, diag = ctrl.step(k * 0.001, plant.q, plant.dq, ref)
        plant.step(tau + xi0)
    assert_allclose(diag["xi_hat"], xi0, atol=0.01 * np.abs(xi0).max())
