"""The observer gain from Eq. 18 (cvxpy): the solution satisfies the LMI (checked with numpy), the ψ bound
against the analytic Ṁ of the 2-DOF arm, Eq. 16 on sampled states, the infeasible case names what
binds, the command's JSON, and the config switch ``observer_gain``."""
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.cli import main
from adbsmc_ros.core.models import TwoLinkModel
from adbsmc_ros.core.observer_gain import (
    design_for_robot,
    eq18_matrix,
    lmi_gain,
    mass_matrix_derivatives,
    observer_bandwidths,
    pose_grid,
)
from adbsmc_ros.core.params import ParameterError

# Solver tolerance: Clarabel's default feasibility tolerance is 1e-8 (relative); the matrices here have
# entries up to ~1e3, so a PSD check allows eigenvalues down to −1e-6 × the matrix scale.
PSD_TOL = 1e-6


@pytest.fixture(scope="module")
def twolink():
    return design_for_robot("twolink")


def test_fd_mass_matrix_derivative_matches_the_analytic_one():
    """∂M/∂q2 of the printed model: −m2 l1 l2 sin q2 [[2, 1], [1, 0]]; ∂M/∂q1 = 0."""
    m = TwoLinkModel()
    for q2 in (-2.0, 0.3, 1.4):
        d = mass_matrix_derivatives(m, np.array([0.5, q2]))
        h = m.m2 * m.l1 * m.l2 * np.sin(q2)
        assert_allclose(d[0], 0.0, atol=1e-9)
        assert_allclose(d[1], -h * np.array([[2.0, 1.0], [1.0, 0.0]]), atol=1e-8)  # FD error O(h²) ≈ 1e-12


def test_psi_bounds_the_analytic_mdot_norm(twolink):
    """max ‖Ṁ‖ over the box at |q̇| ≤ 3 rad/s is m2 l1 l2 (1 + √2) · 3 (at sin q2 = ±1, |q̇2| = 3)."""
    m = TwoLinkModel()
    exact = m.m2 * m.l1 * m.l2 * (1.0 + np.sqrt(2.0)) * 3.0
    assert twolink.psi_grid_max <= exact * (1 + 1e-9)
    assert twolink.psi_grid_max >= 0.95 * exact  # 61 poses on q2 ∈ [−π, π] come within 5 % of the peak
    assert twolink.psi >= exact  # with the 25 % margin the bound holds everywhere


def test_twolink_solution_satisfies_eq18_and_the_cap(twolink):
    r = twolink
    assert r.feasible and r.solver == "CLARABEL"
    Y = np.diag(r.X_inv)
    W = np.array(r.W)
    n = 2
    # Eq. 18 with the solver's W, eigenvalues by numpy
    lam = np.linalg.eigvalsh(eq18_matrix(Y, r.psi * np.eye(n), W))
    assert lam.min() >= -PSD_TOL * np.abs(lam).max(), lam
    # the 1 kHz cap: eig(Y M(q)^-1) <= ω_max on the same poses (and the reported home bandwidths)
    m = TwoLinkModel()
    poses = pose_grid(m, [-np.pi] * 2, [np.pi] * 2, r.n_poses - 1, 0, include=[[np.pi / 2, 0.0]])
    for q in poses:
        assert observer_bandwidths(m, q, r.X_inv).max() <= r.bandwidth_max * (1 + 1e-6)
    assert_allclose(r.bandwidth_home, observer_bandwidths(m, [np.pi / 2, 0.0], r.X_inv))
    assert r.bandwidth_grid["max"] <= r.bandwidth_max * (1 + 1e-6)


def test_eq16_holds_on_sampled_states(twolink):
    """The point of Eq. 18: Y + Yᵀ − Yᵀ ω Y ⪰ Ṁ(q, q̇) for every state in the box (ω = W⁻¹), with the
    analytic Ṁ of the printed model (independent of the finite differences used for ψ)."""
    m = TwoLinkModel()
    Y = np.diag(twolink.X_inv)
    omega = np.linalg.inv(np.array(twolink.W))
    rng = np.random.default_rng(5)
    lhs = 2 * Y - Y @ omega @ Y
    for _ in range(500):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.uniform(-3.0, 3.0, 2)
        assert np.linalg.eigvalsh(lhs - m.mass_matrix_dot(q, dq)).min() >= -PSD_TOL * np.abs(lhs).max()


def test_table1_meets_eq18_but_not_the_cap():
    """Table 1's X⁻¹ = (125, 212.77): 2Y − ψI ≻ 0 (ψ < 1), but eig(Y M⁻¹) reaches 626 1/s > 300."""
    r = design_for_robot("twolink")
    Y = np.diag([125.0, 212.77])
    assert np.linalg.eigvalsh(2 * Y - r.psi * np.eye(2)).min() > 0
    m = TwoLinkModel()
    worst = max(observer_bandwidths(m, [0.0, q2], [125.0, 212.77]).max() for q2 in np.linspace(-np.pi, np.pi, 73))
    assert worst > r.bandwidth_max


def test_infeasible_setup_names_the_binding_constraint():
    """ψ = 1e4 kg·m²/s needs X⁻¹ > 5000 on both joints; the 300 rad/s cap allows far less."""
    r = design_for_robot("twolink", psi_override=1e4)
    assert not r.feasible and r.status.startswith("infeasible")
    assert r.X_inv == []
    text = " ".join(r.binding)
    assert "bandwidth cap" in text and "Eq. 18" in text
    conflict = {pj["joint"]: pj["conflict"] for pj in r.per_joint}
    assert conflict == {"joint1": True, "joint2": True}
    for pj in r.per_joint:
        assert pj["eq18_needs_X_inv_above"] == pytest.approx(5000.0)
    with pytest.raises(ValueError, match="infeasible"):
        lmi_gain("twolink", psi_override=1e4)


@pytest.mark.parametrize("robot", ["panda", "fr3"])
def test_arm_mass_weighted_solution_satisfies_eq18_at_every_pose(robot):
    """Panda and FR3 (their own models, joint boxes and velocity limits): the solver's Y, W meet Eq. 18
    with Ψ = μ M(q) and the bandwidth cap at every pose of the grid (numpy eigenvalues)."""
    from adbsmc_ros.core.observer_gain import PANDA_HOME, ROBOT_LIMITS, robot_model
    from adbsmc_ros.core.robots import robot_spec

    m = robot_model(robot)
    r = design_for_robot(robot, m)
    assert r.feasible and r.psi_mode == "mass" and r.region == 0.3 and r.robot == robot
    spec = robot_spec(robot)
    assert r.dq_max == list(spec.dq_max)  # the robot's own velocity limits
    Y, W = np.diag(r.X_inv), np.array(r.W)
    home = np.array(PANDA_HOME)
    box_lo = np.asarray(ROBOT_LIMITS[robot].get("lower", m.lower))
    box_hi = np.asarray(ROBOT_LIMITS[robot].get("upper", m.upper))
    lo, hi = np.maximum(box_lo, home - 0.3), np.minimum(box_hi, home + 0.3)
    for q in pose_grid(m, lo, hi, r.n_poses - 1, 0, include=[home]):
        M = m.mass_matrix(q)
        lam = np.linalg.eigvalsh(eq18_matrix(Y, r.psi * M, W))
        assert lam.min() >= -PSD_TOL * np.abs(lam).max()
        assert observer_bandwidths(m, q, r.X_inv).max() <= r.bandwidth_max * (1 + 1e-6)


def test_fr3_model_is_the_fr3_controllers_model():
    """``--robot fr3`` designs for the FR3 URDF with config/fr3.yaml's rotor inertia on M's diagonal, and
    within Franka's FR3 joint box (not the Panda's, not the URDF's wider ranges)."""
    import pinocchio as pin

    from adbsmc_ros.core.observer_gain import PANDA_HOME, ROBOT_LIMITS, robot_model
    from adbsmc_ros.core.params import config_path, load_param_file
    from adbsmc_ros.core.robots import fr3_urdf_path, robot_spec

    m = robot_model("fr3")
    assert m.joint_names == robot_spec("fr3").joint_names
    arm = np.asarray(load_param_file(config_path("fr3"))["model_armature"], float)
    raw = pin.buildModelFromUrdf(fr3_urdf_path())  # the URDF alone (no gripper joints in this file)
    M_raw = pin.crba(raw, raw.createData(), np.asarray(PANDA_HOME))
    M_raw = np.triu(M_raw) + np.triu(M_raw, 1).T
    assert_allclose(m.mass_matrix(PANDA_HOME), M_raw + np.diag(arm), rtol=0, atol=1e-12)
    assert ROBOT_LIMITS["fr3"]["lower"] == list(robot_spec("fr3").q_min)
    assert ROBOT_LIMITS["fr3"]["upper"] == list(robot_spec("fr3").q_max)


def test_cli_json_keys(tmp_path):
    path = tmp_path / "og.json"
    assert main(["observer-gain", "--robot", "twolink", "--json", str(path)]) == 0
    doc = json.loads(path.read_text())
    for key in ("robot", "feasible", "X_inv", "psi", "bandwidth_home", "solver", "reference_gain"):
        assert key in doc
    assert doc["robot"] == "twolink" and doc["feasible"] is True and len(doc["X_inv"]) == 2
    assert doc["reference_gain"]["name"] == "table1"


def test_cli_fr3_solves_like_the_panda(tmp_path):
    """``adbsmc observer-gain --robot fr3``: feasible, 7 gains meeting the cap at home, the reference gain is
    the bandwidth rule 50·diag(M(home)) of the FR3 model, and the paper's scalar form is reported too."""
    from adbsmc_ros.core.observer_gain import PANDA_HOME, robot_model

    path = tmp_path / "og_fr3.json"
    assert main(["observer-gain", "--robot", "fr3", "--json", str(path)]) == 0
    doc = json.loads(path.read_text())
    assert doc["robot"] == "fr3" and doc["feasible"] is True and len(doc["X_inv"]) == 7
    assert max(doc["bandwidth_home"]) <= doc["bandwidth_max"] * (1 + 1e-6)
    assert doc["reference_gain"]["name"] == "bandwidth"
    assert_allclose(doc["reference_gain"]["X_inv"], 50.0 * np.diag(robot_model("fr3").mass_matrix(PANDA_HOME)),
                    rtol=1e-12)
    assert "paper_form" in doc and isinstance(doc["paper_form"]["feasible"], bool)


def test_config_switch_selects_the_gain():
    from adbsmc_ros.offline.two_dof import load_paper_config

    _, g_table = load_paper_config()
    assert_allclose(g_table["adbsmc"]["X_inv"], [125.0, 212.77])
    _, g_lmi = load_paper_config(overrides={"observer_gain": "lmi"})
    assert_allclose(g_lmi["adbsmc"]["X_inv"], lmi_gain("twolink"))
    exp, g_bw = load_paper_config(overrides={"observer_gain": "bandwidth", "observer_bandwidth": 40.0})
    assert_allclose(g_bw["adbsmc"]["X_inv"], 40.0 * np.diag(TwoLinkModel().mass_matrix(exp.q0)))
    with pytest.raises(ParameterError, match="observer_gain"):
        load_paper_config(overrides={"observer_gain": "magic"})


def test_panda_config_table1_and_lmi():
    from adbsmc_ros.core.config import load_panda_setup

    s = load_panda_setup(overrides={"observer_gain": "table1"})
    assert_allclose(s.gains["adbsmc"]["X_inv"], [125.0] + [212.77] * 6)
    s = load_panda_setup(overrides={"observer_gain": "lmi"})
    assert_allclose(s.gains["adbsmc"]["X_inv"], lmi_gain("panda", q_home=s.reference_params.q0))


def test_fr3_config_lmi_is_the_fr3_design():
    """config/fr3.yaml with ``observer_gain: lmi`` takes the FR3's solution (not the Panda's cached one)."""
    from adbsmc_ros.core.config import load_panda_setup

    s = load_panda_setup("fr3", overrides={"observer_gain": "lmi"})
    x_fr3 = lmi_gain("fr3", q_home=s.reference_params.q0)
    assert_allclose(s.gains["adbsmc"]["X_inv"], x_fr3)
    assert not np.allclose(x_fr3, lmi_gain("panda", q_home=s.reference_params.q0), rtol=0.05)
