"""The MuJoCo FR3 plant (``robot: fr3``) against the FR3 Pinocchio model and physical identities, its FCI
limits, and one offline closed-loop FR3 run of ADBSMC (no wall-clock assertions)."""
from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.params import config_path, load_param_file
from adbsmc_ros.core.robots import FR3_ARM_JOINTS, robot_model, robot_spec
from adbsmc_ros.fci.rules import FCI_SCHEMA
from sim_bridge.mujoco_backend import MujocoBackend, robot_defaults
from sim_bridge.panda_plant import HOME_Q, PandaPlant

# As for the Panda (test_panda_plant.py): MuJoCo and Pinocchio read the same URDF numbers at full double
# precision and run exact algorithms; they differ by rounding (~1e-14); 1e-10 leaves room.
MODEL_ATOL = 1e-10
# Holding (as test_panda_plant.py): the added gravity equals the plant's to ~1e-14 N·m; through M⁻¹
# (with the FR3's rotor inertia ≥ 0.2 kg·m² on every joint, λ_max(M⁻¹) < 5 1/(kg·m²); without it the
# wrist's ~1e-4 kg·m² gives < 1e4) that is < 1e-9 rad over 2 s; 1e-8 rad leaves margin for rounding.
HOLD_DRIFT = 1e-8
IDEAL = {"robot": "fr3", "friction": False, "armature": False, "payload_mass": 0.0}


@pytest.fixture(scope="module")
def fr3_model():
    return robot_model(robot_spec("fr3"))


def _configurations(count, seed):
    spec = robot_spec("fr3")
    rng = np.random.default_rng(seed)
    return [rng.uniform(spec.q_min, spec.q_max) for _ in range(count)]


def test_fr3_mass_matrix_and_gravity_equal_pinocchio(fr3_model):
    plant = PandaPlant(IDEAL)
    assert plant.robot == "fr3" and plant.joint_names == FR3_ARM_JOINTS == fr3_model.joint_names
    for q in _configurations(10, seed=1):
        plant.reset(q0=q)
        assert_allclose(plant.mass_matrix(), fr3_model.mass_matrix(q), rtol=0, atol=MODEL_ATOL, err_msg=f"M at {q}")
        assert_allclose(plant.gravity(), fr3_model.gravity(q), rtol=0, atol=MODEL_ATOL, err_msg=f"G at {q}")
        assert_allclose(plant.true_gravity(q), fr3_model.gravity(q), rtol=0, atol=MODEL_ATOL)


def test_fr3_plant_rotor_inertia_is_the_controller_models(fr3_model):
    """The default plant's armature = config/fr3.yaml's model_armature: its M(q) is the FR3 controller's."""
    arm = load_param_file(config_path("fr3"))["model_armature"]
    plant = PandaPlant({"robot": "fr3", "friction": False})
    ctrl_model = robot_model(robot_spec("fr3"), arm)
    for q in _configurations(5, seed=2):
        assert_allclose(plant.mass_matrix(q), ctrl_model.mass_matrix(q), rtol=0, atol=MODEL_ATOL)
        assert_allclose(plant.mass_matrix(q) - fr3_model.mass_matrix(q), np.diag(arm), rtol=0, atol=MODEL_ATOL)


@pytest.mark.parametrize("friction", [False, True])
def test_fr3_zero_command_plus_gravity_holds_home(friction):
    plant = PandaPlant({"robot": "fr3", "friction": friction})
    for _ in range(2000):  # 2 s
        plant.step(plant.gravity())
    assert_allclose(plant.q, HOME_Q, rtol=0, atol=HOLD_DRIFT, err_msg="FR3 drifted under gravity compensation")
    assert_allclose(plant.dq, 0.0, rtol=0, atol=HOLD_DRIFT)


def test_fr3_unsupported_arm_falls_without_contacts():
    """No collision geometry in the FR3 model (the URDF has none offline): the falling arm never
    makes a contact, and the only geom is the floor plane."""
    plant = PandaPlant(IDEAL)
    assert plant.model.ngeom == 1
    q0 = plant.q
    for _ in range(300):
        plant.step(np.zeros(7))
        assert plant.contacts() == 0
    assert np.abs(plant.q - q0).max() > 0.05  # it fell (gravity acts)
    assert "fr3_link8" in plant.body_names and "panda_hand" not in plant.body_names


def test_fr3_wrench_at_the_flange_is_jacobian_transpose(fr3_model):
    """A wrench on fr3_link8 (the FR3's K frame) enters as Jᵀ w and is recovered by wrench_ext_hat."""
    plant = PandaPlant({"robot": "fr3"})
    w = np.array([3.0, -2.0, 5.0, 0.1, 0.2, -0.3])
    for _ in range(5):
        plant.step_braked(wrench=("fr3_link8", w[:3], w[3:]))
    J = fr3_model.frame_jacobian("fr3_link8", plant.q)
    assert_allclose(plant.external_torque_truth(), J.T @ w, rtol=0, atol=1e-9)
    assert_allclose(plant.wrench_ext_hat(J.T @ w), w, rtol=0, atol=1e-8)


def test_fci_limits_follow_the_robot():
    """robot: fr3 → FCI's limits are the FR3's (core/robots.py); panda → exactly the schema's defaults."""
    spec = robot_spec("fr3")
    fp = MujocoBackend({"robot": "fr3"}).fci.params
    for k, v in (("q_min", spec.q_min), ("q_max", spec.q_max), ("dq_max", spec.dq_max), ("tau_max", spec.tau_max)):
        assert_allclose(fp[k], v, rtol=0, atol=0, err_msg=k)
    panda = robot_defaults("panda")
    for k in ("q_min", "q_max", "dq_max", "tau_max", "tau_rate_max"):
        assert_allclose(panda[k], FCI_SCHEMA[k].default, rtol=0, atol=0, err_msg=k)
    assert MujocoBackend({}).fci.params.q_min.tolist() == list(FCI_SCHEMA["q_min"].default)
    # the FR3's joint-6 range starts at 0.5445 rad: a q0 the Panda allows is refused on the FR3
    from adbsmc_ros.core.params import ParameterError

    with pytest.raises(ParameterError, match="q0"):
        MujocoBackend({"robot": "fr3", "q0": [0.0, -0.785, 0.0, -2.356, 0.0, 0.3, 0.785]})


# Offline closed loop: ADBSMC on the FR3 plant (friction, rotor inertia on), random scenario, 4 s, the
# FR3 setup (config/fr3.yaml). Bound: after the 1 s ramp-in the joint-1/2 error stays below 1 % of the
# reference's 0.2 rad amplitude (2e-3 rad; measured max 2.2e-4 rad, RMS 8.3e-5 rad; the Panda's same run:
# 6.3e-4 and 1.9e-4 rad), with no FCI error.
TRACK_MAX = 2e-3


def test_fr3_offline_adbsmc_tracks():
    from adbsmc_ros.offline.panda import run_offline

    r = run_offline("adbsmc", "random", duration=4.0, config="fr3")
    assert r.info["robot"] == "fr3" and r.joint_names == FR3_ARM_JOINTS
    assert r.info["errors"] == [] and r.info["law_failures"] == 0
    settled = r.t >= 1.0
    e = r.e[settled][:, :2]
    assert np.all(np.isfinite(r.q))
    assert np.abs(e).max() < TRACK_MAX, f"max |e| after 1 s = {np.abs(e).max():.3e} rad"
