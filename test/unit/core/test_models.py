"""Model identities: Property 3 for the 2-DOF model, Pinocchio's algorithm identities for the Panda."""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.models import PANDA_ARM_JOINTS, ScaledModel, TwoLinkModel

# Round-off tolerance for identities between floating-point algorithms on O(1..100) quantities.
ID_TOL = 1e-9


def test_two_link_property3_skew_symmetry(rng):
    """Ṁ − 2C is skew-symmetric (paper Property 3) at random states, with the analytic Ṁ."""
    m = TwoLinkModel()
    for _ in range(50):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        N = m.mass_matrix_dot(q, dq) - 2.0 * m.coriolis(q, dq)
        assert_allclose(N + N.T, 0.0, atol=ID_TOL, err_msg=f"q={q}, dq={dq}")


def test_two_link_mass_matrix_dot_matches_finite_difference(rng):
    """The analytic Ṁ used above equals a central difference of M along q̇ (independent slow path)."""
    m = TwoLinkModel()
    h = 1e-6  # central difference: error O(h²) ~ 1e-12, round-off ~ 1e-10
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        fd = (m.mass_matrix(q + h * dq) - m.mass_matrix(q - h * dq)) / (2 * h)
        assert_allclose(m.mass_matrix_dot(q, dq), fd, atol=1e-7)


def test_two_link_as_printed_and_positive_definite():
    m = TwoLinkModel()
    M = m.mass_matrix(np.array([0.3, 0.0]))
    # Table 1 numbers by hand: M11 = 2*0.16 + 0.04 + 2*0.08 = 0.52, M12 = 0.04 + 0.08, M22 = 0.04 + 5
    assert_allclose(M, [[0.52, 0.12], [0.12, 5.04]], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    assert_allclose(m.gravity(np.array([0.0, 0.0])), [(0.2 + 0.4) * 9.8 + 0.2 * 9.8, 0.2 * 9.8], atol=1e-12)


def test_two_link_fast_forward_dynamics_equals_general(rng):
    """The scalar fast path fd2 equals M⁻¹(τ − Cq̇ − G), also for a scaled plant."""
    base = TwoLinkModel()
    for model in (base, ScaledModel(base, 1.2)):
        for _ in range(20):
            q, dq, tau = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2), rng.uniform(-20, 20, 2)
            assert_allclose(model.fd2(*q, *dq, *tau), model.forward_dynamics(q, dq, tau), rtol=1e-12, atol=1e-12)


def test_panda_model_is_seven_arm_joints(panda_model):
    assert panda_model.n == 7
    assert panda_model.joint_names == PANDA_ARM_JOINTS


def test_panda_pinocchio_identities(panda_model, rng):
    """nonlinear effects = C q̇ + G, gravity = RNEA(q, 0, 0), C q̇ = RNEA(q, q̇, 0) − RNEA(q, 0, 0),
    M q̈ + nle = RNEA(q, q̇, q̈), and Ṁ − 2C skew (Ṁ by central difference)."""
    m = panda_model
    lo, hi = m.lower, m.upper
    z = np.zeros(7)
    for _ in range(10):
        q = rng.uniform(lo, hi)
        dq, ddq = rng.uniform(-1.5, 1.5, 7), rng.uniform(-3, 3, 7)
        G, C, M = m.gravity(q), m.coriolis(q, dq), m.mass_matrix(q)
        assert_allclose(m.nonlinear_effects(q, dq), C @ dq + G, atol=ID_TOL)
        assert_allclose(G, m.rnea(q, z, z), atol=ID_TOL)
        assert_allclose(C @ dq, m.rnea(q, dq, z) - m.rnea(q, z, z), atol=ID_TOL)
        assert_allclose(M @ ddq + m.nonlinear_effects(q, dq), m.rnea(q, dq, ddq), atol=1e-8)
        assert_allclose(M, M.T, atol=0)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        h = 1e-6
        Mdot = (m.mass_matrix(q + h * dq) - m.mass_matrix(q - h * dq)) / (2 * h)
        N = Mdot - 2 * C
        assert_allclose(N + N.T, 0.0, atol=1e-6, err_msg="Ṁ − 2C not skew (finite-difference tolerance 1e-6)")


def test_panda_home_mass_matrix_diagonal(panda_model):
    """PANDA_NOTES/PAPER_NOTES quote the home-pose diagonal 0.53, 1.55, 0.98, 0.96, 0.043, 0.054, 0.007."""
    q = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
    assert_allclose(np.diag(panda_model.mass_matrix(q)), [0.53, 1.55, 0.98, 0.96, 0.043, 0.054, 0.007], rtol=0.02, atol=5e-4)


def test_unknown_joint_raises():
    from adbsmc_ros.core.models import PinocchioModel

    with pytest.raises(ValueError, match="not in"):
        PinocchioModel(joint_names=("panda_joint1", "fer_joint2"))


def test_scaled_model_rejects_bad_factor():
    with pytest.raises(ValueError):
        ScaledModel(TwoLinkModel(), 0.0)
