"""The MuJoCo Panda plant against Pinocchio and physical identities (no wall-clock assertions)."""
from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.models import PinocchioModel
from adbsmc_ros.core.params import ParameterError
from sim_bridge.panda_mjcf import ARM_JOINTS, build_panda_mjcf
from sim_bridge.panda_plant import HOME_Q, PLANT_SCHEMA, PandaPlant, SimulationDiverged

# MuJoCo and Pinocchio read the same URDF numbers at full double precision (our MJCF translator
# writes repr() floats) and run different but exact algorithms (CRB vs CRBA, RNE vs RNEA): they
# differ only by floating-point rounding, observed ~1e-14; 1e-10 leaves room for other platforms.
MODEL_ATOL = 1e-10

IDEAL = {"friction": False, "armature": False, "payload_mass": 0.0}


@pytest.fixture(scope="module")
def pin_model():
    return PinocchioModel()


@pytest.fixture(scope="module")
def ideal_plant():
    return PandaPlant(IDEAL)


def random_configurations(pin_model, count, seed):
    rng = np.random.default_rng(seed)
    return [rng.uniform(pin_model.lower, pin_model.upper) for _ in range(count)]


def kinetic_energy(plant):
    dq = plant.dq
    return 0.5 * dq @ plant.mass_matrix() @ dq


# -- model identity ----------------------------------------------------------------------------

def test_mass_matrix_and_gravity_equal_pinocchio(ideal_plant, pin_model):
    assert ideal_plant.n == 7 and ideal_plant.joint_names == ARM_JOINTS == pin_model.joint_names
    for q in random_configurations(pin_model, 10, seed=1):
        ideal_plant.reset(q0=q)
        assert_allclose(ideal_plant.mass_matrix(), pin_model.mass_matrix(q), rtol=0, atol=MODEL_ATOL,
                        err_msg=f"M(q) differs at q={q}")
        assert_allclose(ideal_plant.gravity(), pin_model.gravity(q), rtol=0, atol=MODEL_ATOL,
                        err_msg=f"G(q) differs at q={q}")
        assert_allclose(ideal_plant.gravity(q), ideal_plant.true_gravity(q), rtol=0, atol=MODEL_ATOL)


def test_armature_adds_to_the_diagonal(pin_model):
    plant = PandaPlant({**IDEAL, "armature": True})
    q = np.array(HOME_Q)
    expected = pin_model.mass_matrix(q) + np.diag(plant.params.armature_values)
    assert_allclose(plant.mass_matrix(q), expected, rtol=0, atol=MODEL_ATOL)
    assert_allclose(plant.gravity(q), pin_model.gravity(q), rtol=0, atol=MODEL_ATOL)


# -- dynamics ------------------------------------------------------------------------------------

# Holding: the added gravity equals the plant's to ~1e-14 N·m; through M⁻¹ (largest eigenvalue of
# M⁻¹ < 1e3 1/(kg·m²)) that is an acceleration < 1e-11 rad/s², i.e. < 1e-10 rad over 2 s.
# 1e-8 rad bounds it with margin for rounding accumulated over 4000 physics steps.
HOLD_DRIFT = 1e-8


@pytest.mark.parametrize("friction", [False, True])
def test_zero_command_plus_gravity_holds_home(friction):
    plant = PandaPlant({**IDEAL, "friction": friction})
    q_home = np.array(HOME_Q)
    for _ in range(2000):  # 2 s
        plant.step(plant.gravity())
    assert plant.t == pytest.approx(2.0, abs=1e-9)
    assert_allclose(plant.q, q_home, rtol=0, atol=HOLD_DRIFT, err_msg="arm drifted from home under gravity compensation")
    assert_allclose(plant.dq, 0.0, rtol=0, atol=HOLD_DRIFT)


def _rk4_aba(pin_model, q, v, T, h):
    def f(q, v):
        return v, pin_model.aba(q, v, np.zeros(7))

    for _ in range(round(T / h)):
        k1q, k1v = f(q, v)
        k2q, k2v = f(q + 0.5 * h * k1q, v + 0.5 * h * k1v)
        k3q, k3v = f(q + 0.5 * h * k2q, v + 0.5 * h * k2v)
        k4q, k4v = f(q + h * k3q, v + h * k3v)
        q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q, v


def test_unsupported_arm_falls_as_aba_predicts(ideal_plant, pin_model):
    T = 0.05
    q0 = np.array(HOME_Q)
    ideal_plant.reset()
    for _ in range(round(T / ideal_plant.control_dt)):
        ideal_plant.step(np.zeros(7))
        assert ideal_plant.contacts() == 0
    q_ref, _ = _rk4_aba(pin_model, q0, np.zeros(7), T, h=1e-4)  # RK4 error ~h⁴: negligible
    # Semi-implicit Euler with step h under acceleration a has a global position error ≈ a·T·h/2
    # (constant a: h·Σk = a·T²/2 + a·T·h/2). Bound with the largest |q̈| on the path, times 2.
    a_max = max(np.abs(pin_model.aba(q, np.zeros(7), np.zeros(7))).max() for q in (q0, q_ref))
    tol = 2.0 * a_max * T * ideal_plant.physics_dt / 2.0
    assert np.abs(q_ref - q0).max() > 20 * tol, "the comparison must resolve the fall"
    assert_allclose(ideal_plant.q, q_ref, rtol=0, atol=tol, err_msg="q(50 ms) differs from RK4 of aba")


def test_same_inputs_same_trajectory():
    a, b = PandaPlant(), PandaPlant()
    rng = np.random.default_rng(3)
    for _ in range(200):
        tau = a.gravity() + rng.normal(0.0, 1.0, 7)
        a.step(tau)
        b.step(tau)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.dq, b.dq)
    assert np.array_equal(a.tau_ext_hat(), b.tau_ext_hat())


def test_divergence_raises_and_requires_reset():
    plant = PandaPlant(IDEAL)
    with pytest.raises(SimulationDiverged):
        plant.step(np.full(7, 1e15))  # q̈ beyond MuJoCo's 1e10 bound: instability warning
    with pytest.raises(SimulationDiverged):
        plant.step(plant.gravity())
    plant.reset()
    plant.step(plant.gravity())
    assert np.isfinite(plant.q).all()
    fast = PandaPlant({**IDEAL, "max_joint_speed": 5.0})
    with pytest.raises(SimulationDiverged):
        for _ in range(200):
            fast.step(fast.gravity() + np.array([0, 0, 0, 0, 0, 0, 12.0]))  # joint 7 spins up past 5 rad/s


def test_bad_inputs_are_errors_not_nan(ideal_plant):
    ideal_plant.reset()
    with pytest.raises(ValueError):
        ideal_plant.step(np.full(7, np.nan))
    with pytest.raises(ValueError):
        ideal_plant.step(np.zeros(6))
    with pytest.raises(ValueError):
        ideal_plant.step(np.zeros(7), wrench=("no_such_body", [0, 0, 1], [0, 0, 0]))


# -- friction --------------------------------------------------------------------------------------

def test_friction_opposes_motion():
    plant = PandaPlant({**IDEAL, "friction": True, "n_substeps": 1})
    # τ_f is a sigmoid minus its value at 0: increasing and zero at rest, so it has the sign of q̇.
    for dq in np.linspace(-2.0, 2.0, 41):
        if dq == 0.0:
            assert_allclose(plant.friction_torque(np.zeros(7)), 0.0, atol=1e-15)
            continue
        tau_f = plant.friction_torque(np.full(7, dq))
        assert np.all(np.sign(tau_f) == np.sign(dq)), f"friction does not oppose q̇ = {dq}"
    # It is applied: with one substep and no armature, τ − τ_J is exactly τ_f(q̇ at the step start).
    dq0 = np.array([0.3, -0.2, 0.1, -0.4, 0.5, -0.6, 0.7])
    plant.reset(dq0=dq0)
    tau = plant.gravity()
    plant.step(tau)
    assert_allclose(tau - plant.tau_J(), plant.friction_torque(dq0), rtol=0, atol=1e-12)


def test_friction_dissipates_kinetic_energy():
    dq0 = np.full(7, 0.5)
    energies = {}
    for friction in (False, True):
        plant = PandaPlant({**IDEAL, "friction": friction})
        plant.reset(dq0=dq0)
        e0 = kinetic_energy(plant)
        work = 0.0
        for _ in range(100):
            dq_before = plant.dq
            tau = plant.gravity()  # exact compensation: only friction does work
            plant.step(tau)
            work += (tau - plant.tau_J()) @ (0.5 * (dq_before + plant.dq)) * plant.control_dt
        energies[friction] = (e0, kinetic_energy(plant), work)
    e0, e_free, _ = energies[False]
    _, e_fric, w_fric = energies[True]
    # Without friction the integrator conserves energy to ~1e-3 relative over 0.1 s.
    drift = abs(e_free - e0)
    assert drift < 2e-3 * e0
    assert w_fric > 0.05 * e0
    # energy balance: ΔKE = −W_friction, up to the integrator's drift (+ an O(h) quadrature term).
    assert abs((e_fric - e0) + w_fric) < 2 * drift + 0.02 * w_fric


# -- readouts: tau_J, external torque truth and estimate ------------------------------------------

# The estimate uses the finite-difference q̈ over 1 ms and the model at the end-of-period sample:
# an O(control_dt) error, observed ~2e-3 N·m while moving at ~1 rad/s; 1e-2 N·m is three orders
# below the smallest reflex threshold (14 N·m).
ESTIMATE_ATOL = 1e-2


def test_tau_ext_hat_estimates_a_joint_disturbance():
    plant = PandaPlant()  # defaults: friction on — τ_J excludes friction, so the estimate does too
    tau_ext = np.array([2.0, -2.0, 1.0, 1.0, 0.5, -0.5, 0.3])
    for _ in range(100):  # 100 ms ≫ 1/(2π·100 Hz) filter constant
        plant.step(plant.gravity(), tau_ext=tau_ext)
    assert np.abs(plant.dq).max() > 0.1, "the disturbance must move the arm"
    assert_allclose(plant.external_torque_truth(), tau_ext, rtol=0, atol=1e-12)
    assert_allclose(plant.tau_ext_hat(), tau_ext, rtol=0, atol=ESTIMATE_ATOL)


def test_wrench_truth_is_jacobian_transpose(pin_model):
    plant = PandaPlant(IDEAL)
    force, torque = np.array([5.0, -3.0, -10.0]), np.array([0.2, 0.1, -0.3])
    q = np.array(HOME_Q)
    J = pin_model.frame_jacobian("panda_link8", q)  # at the frame origin, world-aligned
    expected = J.T @ np.concatenate([force, torque])
    plant.step_braked(wrench=("panda_link8", force, torque))
    assert_allclose(plant.external_torque_truth(), expected, rtol=0, atol=1e-10)
    # while moving: J changes with q within the period (|Δq| ~ 1e-5 rad, |J| ~ 1 m): ≲ 1e-3 N·m
    plant.step(plant.gravity(), wrench=("panda_link8", force, torque))
    assert_allclose(plant.external_torque_truth(), expected, rtol=0, atol=1e-3)


def test_floor_contact_appears_in_truth():
    plant = PandaPlant({**IDEAL, "friction": True})
    for _ in range(1500):  # unsupported arm falls onto the floor
        plant.step(np.zeros(7))
        if plant.contacts():
            break
    assert plant.contacts() > 0
    for _ in range(5):
        plant.step(np.zeros(7))
    assert np.abs(plant.external_torque_truth()).max() > 0.1


def test_payload_changes_truth_not_gravity(pin_model):
    mass, com = 1.5, np.array([0.01, -0.02, 0.08])
    plant = PandaPlant({**IDEAL, "payload_mass": mass, "payload_com": com.tolist()})
    nominal = PandaPlant(IDEAL)
    for q in random_configurations(pin_model, 3, seed=7):
        assert_allclose(plant.gravity(q), nominal.gravity(q), rtol=0, atol=MODEL_ATOL)
        # independent payload gravity: G_p = J_pᵀ (0, 0, m g) with J_p the Jacobian of the payload point
        J = pin_model.frame_jacobian("panda_link8", q)
        fid = pin_model.model.getFrameId("panda_link8")
        r = pin_model.data.oMf[fid].rotation @ com
        skew = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
        J_p = J[:3] - skew @ J[3:]
        expected = pin_model.gravity(q) + J_p.T @ np.array([0.0, 0.0, mass * 9.81])
        assert_allclose(plant.true_gravity(q), expected, rtol=0, atol=1e-9)
        assert not np.allclose(plant.mass_matrix(q), nominal.mass_matrix(q), atol=1e-3)
    # braked at home: the estimate converges to the unmodelled load, the truth stays zero
    plant.reset()
    for _ in range(100):
        plant.step_braked()
    q = plant.q
    assert_allclose(plant.external_torque_truth(), 0.0, atol=0)
    assert_allclose(plant.tau_ext_hat(), plant.gravity(q) - plant.true_gravity(q), rtol=0, atol=1e-9)


def test_step_braked_holds_and_advances_time(ideal_plant):
    ideal_plant.reset(dq0=np.full(7, 0.1))
    q = ideal_plant.q
    for _ in range(10):
        ideal_plant.step_braked(tau_ext=np.ones(7))
    assert ideal_plant.t == pytest.approx(10 * ideal_plant.control_dt)
    assert np.array_equal(ideal_plant.q, q)
    assert np.array_equal(ideal_plant.dq, np.zeros(7))
    assert_allclose(ideal_plant.tau_J(), ideal_plant.true_gravity() - 1.0, atol=1e-12)
    ideal_plant.step(ideal_plant.gravity())  # resumes from rest
    assert np.isfinite(ideal_plant.q).all()


# -- configuration ---------------------------------------------------------------------------------

def test_physics_dt_contradiction_is_a_parameter_error():
    with pytest.raises(ParameterError, match="physics_dt"):
        PandaPlant({"control_dt": 0.001, "n_substeps": 2, "physics_dt": 0.001})
    plant = PandaPlant({"control_dt": 0.001, "n_substeps": 4, "physics_dt": 0.00025})
    assert plant.physics_dt == pytest.approx(0.00025)
    assert plant.model.opt.timestep == pytest.approx(0.00025)
    with pytest.raises(ParameterError, match="unknown"):
        PandaPlant({"no_such_parameter": 1})
    with pytest.raises(ParameterError, match="payload_com"):
        PandaPlant({"payload_com": [0.0, 0.0]})
    assert PLANT_SCHEMA.defaults()["n_substeps"] == 2


def test_mjcf_is_cached_and_keyed_by_options(tmp_path):
    a = build_panda_mjcf(timestep=0.0005, cache_dir=str(tmp_path))
    b = build_panda_mjcf(timestep=0.0005, cache_dir=str(tmp_path))
    c = build_panda_mjcf(timestep=0.00025, cache_dir=str(tmp_path))
    assert a == b and a != c
    with open(a, encoding="utf-8") as fh:
        text = fh.read()
    assert ".dae" not in text and "link7.stl" in text and "actuator" not in text


def test_viewer_never_fails_headless(monkeypatch, ideal_plant):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert ideal_plant.launch_viewer() is False
    ideal_plant.close_viewer()


def test_wrench_ext_hat_recovers_a_wrench_at_the_hand():
    """O_F_ext_hat_K: a wrench applied at panda_hand is recovered from τ̂_ext = Jᵀ w (J full row rank)."""
    plant = PandaPlant(IDEAL)
    w = np.array([6.0, -4.0, -10.0, 0.5, 0.2, -0.3])
    for _ in range(200):  # brakes hold, filter (100 Hz, 1 ms) converges: (1 - 0.47)^200 ≈ 0
        plant.step_braked(wrench=("panda_hand", w[:3], w[3:]))
    # τ̂ = G0 - τ_J = truth exactly when braked without payload; the 6x6 solve adds rounding only
    assert_allclose(plant.wrench_ext_hat(), w, rtol=0, atol=1e-8)
    # independent path: Pinocchio's Jacobian of the hand frame, least squares
    pin = PinocchioModel()
    J = pin.frame_jacobian("panda_hand", plant.q)
    assert_allclose(plant.wrench_ext_hat(J.T @ w), w, rtol=0, atol=1e-8)
    # a pure joint torque that no hand wrench explains gives the least-squares wrench, finite
    assert np.isfinite(plant.wrench_ext_hat(np.array([0, 0, 0, 0, 0, 0, 1.0]))).all()
