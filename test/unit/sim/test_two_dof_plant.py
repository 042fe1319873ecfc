"""The 2-DOF RK4 plant: physics checks and the fast path against the general (slow) path."""
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from adbsmc_ros.core.disturbances import PaperW
from adbsmc_ros.core.models import ScaledModel, TwoLinkModel
from sim_bridge.two_link_plant import SimulationDiverged, TwoDofPlant


def kinetic_energy(m, q, dq):
    return 0.5 * dq @ m.mass_matrix(q) @ dq


def test_gravity_compensated_free_motion_conserves_kinetic_energy():
    """With τ = G(q) held per period the arm moves freely: d/dt(½ q̇ᵀ M q̇) = q̇ᵀ(τ − G) (Property 3).
    Over 1 s of ZOH the τ − G mismatch within a period is O(dt·|Ġ|), so energy drifts by
    < 1e-3 relative; RK4's own error is far smaller (h = 0.25 ms)."""
    m = TwoLinkModel()
    plant = TwoDofPlant(m, 0.001, 4)
    plant.reset([0.3, -0.5], [1.0, -2.0])
    E0 = kinetic_energy(m, plant.q, plant.dq)
    for _ in range(1000):
        plant.step(m.gravity(plant.q))
    assert abs(kinetic_energy(m, plant.q, plant.dq) - E0) / E0 < 1e-3


def test_total_energy_conserved_without_torque():
    """τ = 0: kinetic + potential energy conserved; potential from G = ∂V/∂q of the printed G:
    V = (m1 l2 + m2 l1) g sin q1 + m2 l2 g sin(q1 + q2)."""
    m = TwoLinkModel()
    plant = TwoDofPlant(m, 0.001, 4)
    plant.reset([0.2, 0.4], [0.0, 0.0])

    def V(q):
        return (m.m1 * m.l2 + m.m2 * m.l1) * m.g * np.sin(q[0]) + m.m2 * m.l2 * m.g * np.sin(q[0] + q[1])

    E0 = kinetic_energy(m, plant.q, plant.dq) + V(plant.q)
    for _ in range(2000):
        plant.step(np.zeros(2))
    E = kinetic_energy(m, plant.q, plant.dq) + V(plant.q)
    assert abs(E - E0) < 1e-8  # RK4 at 0.25 ms: local error O(h^5); measured ~1e-12 J


def test_fast_path_equals_general_path():
    m = ScaledModel(TwoLinkModel(), 1.2)
    w = PaperW()
    fast, slow = TwoDofPlant(m, 0.001, 4, fast=True), TwoDofPlant(m, 0.001, 4, fast=False)
    assert fast.fast and not slow.fast
    for p in (fast, slow):
        p.reset([1.0, 0.1], [0.0, 0.1])
    rng = np.random.default_rng(3)
    for _ in range(300):
        tau = rng.uniform(-10, 10, 2)
        fast.step(tau, lambda q, dq: w(0.0, q, dq))
        slow.step(tau, lambda q, dq: w(0.0, q, dq))
    assert_allclose(fast.q, slow.q, rtol=0, atol=1e-10)
    assert_allclose(fast.dq, slow.dq, rtol=0, atol=1e-9)


def test_divergence_raises_instead_of_nan():
    plant = TwoDofPlant(TwoLinkModel(), 0.001, 2)
    plant.reset([0.0, 0.0], [0.0, 0.0])
    with pytest.raises(SimulationDiverged):
        for _ in range(1000):
            plant.step(np.array([1e9, -1e9]))
    with pytest.raises(ValueError, match="finite"):
        plant.step(np.array([np.nan, 0.0]))


def test_time_is_exact_multiple_of_control_dt():
    plant = TwoDofPlant(TwoLinkModel(), 0.001, 3)
    plant.reset([0.0, 0.0], [0.0, 0.0])
    for _ in range(1234):
        plant.step(np.zeros(2))
    assert plant.t == 1234 * 0.001


@pytest.mark.parametrize("compiled_path", [True, False])
@pytest.mark.parametrize("case,overrides", [("case_one", {}), ("case_two", {"command_delay": 2, "friction_scale": 1.0})])
def test_run_case_record_is_the_closed_loop_by_hand(paper_config, compiled_path, case, overrides):
    """run_case's record (which evaluates the reference and the held disturbance for all instants at
    once, records a cycle in one kernel call and ξ = w(q) + the held part after the loop) against the
    closed loop written out step by step from the same objects: every array bit for bit, on the compiled
    and the numpy path."""
    from adbsmc_ros.core import compiled
    from adbsmc_ros.core.controllers import make_controller
    from adbsmc_ros.core.references import PaperSinusoid
    from adbsmc_ros.offline.two_dof import (FRICTION_COULOMB, FRICTION_V0, FRICTION_VISCOUS,
                                                         disturbance_for, load_paper_config, plant_model_for,
                                                         run_case)
    from sim_bridge.two_link_plant import PaperStateDisturbance

    exp, gains = load_paper_config(overrides=overrides)
    before = compiled.set_enabled(compiled_path)
    try:
        r = run_case("adbsmc", case, exp, gains, duration=1.5)
        nominal = TwoLinkModel()
        ctrl = make_controller("adbsmc", nominal, gains["adbsmc"])
        plant = TwoDofPlant(plant_model_for(exp, nominal), exp.control_dt, exp.n_substeps)
        w, held = disturbance_for(case, exp, nominal.g)
    finally:
        compiled.set_enabled(before)
    assert ctrl.compiled == plant.compiled == compiled_path
    fs = exp.friction_scale
    w_state = PaperStateDisturbance(2.0 * w.g * w.scale, fs * FRICTION_VISCOUS, fs * FRICTION_COULOMB, FRICTION_V0,
                                    friction=fs > 0.0)
    ref, pending = PaperSinusoid(), [np.zeros(2) for _ in range(exp.command_delay)]
    q0, dq0 = np.array(exp.q0), np.array(exp.dq0)
    plant.reset(q0, dq0)
    ctrl.reset(0.0, q0, dq0)
    assert r.t.size == 1500
    for k in range(r.t.size):
        t = k * exp.control_dt
        assert r.t[k] == t
        q, dq = plant.q, plant.dq
        rk = ref(r.t[k])
        tau, diag = ctrl.step(t, q, dq, rk)
        for name, got, want in (("q", r.q[k], q), ("dq", r.dq[k], dq), ("q_d", r.q_d[k], rk.q_d),
                                ("dq_d", r.dq_d[k], rk.dq_d), ("tau", r.tau[k], tau)):
            assert_array_equal(got, want, err_msg=f"{name} {k}")
        xi_held = held(r.t[k])
        assert_array_equal(r.xi[k], w(t, q, dq) + xi_held, err_msg=f"xi {k}")
        for name, v in diag.items():
            assert_array_equal(r.internals[name][k], v, err_msg=f"{name} {k}")
        pending.append(np.array(tau, dtype=float))
        plant.step(pending.pop(0) + xi_held, w_state)
    if case == "case_two":
        assert np.abs(r.xi[1400] - r.xi[1200]).max() > 10.0  # Case Two's step is in the record


# -- the closed loop in one C call (adbsmc_ros/offline/_loop_kernels.c; docs/speed.md) -------------

RECORD = ("t", "q", "dq", "q_d", "dq_d", "tau", "xi")


def _both_loops(paper_config_overrides, case, **kw):
    from adbsmc_ros.offline.two_dof import load_paper_config, run_case

    exp, gains = load_paper_config(overrides=paper_config_overrides)
    fast = run_case("adbsmc", case, exp, gains, duration=1.5, **kw)
    ref = run_case("adbsmc", case, exp, gains, duration=1.5, loop_kernel=False, **kw)
    return fast, ref


@pytest.mark.skipif("not __import__('adbsmc_ros.core.compiled', fromlist=['x']).enabled("
                    "'adbsmc_ros.offline._loop_kernels')", reason="compiled path off")
@pytest.mark.parametrize("case,overrides,kw", [
    ("case_one", {}, {}),
    ("case_two", {"friction_scale": 1.0, "payload": 0.5, "mass_error": [0.1, -0.2]}, {}),
    ("case_one", {"adbsmc.observer": False, "plant_scale": 1.0}, {}),
    ("case_two", {"observer_gain": "bandwidth", "w_scale": 2.0, "adbsmc.K_hat0": [1.0, 0.5, 0.2]}, {}),
])
def test_the_loop_kernel_records_what_the_loop_of_calls_records(case, overrides, kw):
    """The whole closed loop in one C call (the same C as the per-call kernels, in the loop's order)
    against run_case's loop of Python calls on the same objects: every array and every internal bit for
    bit (the same operations: no tolerance), with and without the observer, with friction, payload, mass
    errors, another observer gain and other initial gains. (The printed sign diverges within 20 ms: the
    error test below covers a run that does not finish.)"""
    fast, ref = _both_loops(overrides, case, **kw)
    assert fast.info["loop"] == "compiled" and ref.info["loop"] == "python"
    for name in RECORD:
        assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
    assert list(fast.internals) == list(ref.internals)
    for name, v in ref.internals.items():
        assert fast.internals[name].shape == v.shape
        assert_array_equal(fast.internals[name], v, err_msg=name)


def test_the_loop_kernel_is_taken_only_where_it_applies(paper_config):
    """Another controller, a command delay or the compiled path off: the loop of Python calls."""
    from adbsmc_ros.core import compiled
    from adbsmc_ros.offline.two_dof import load_paper_config, run_case

    exp, gains = paper_config
    on = compiled.enabled("adbsmc_ros.offline._loop_kernels")
    assert run_case("adbsmc", "case_one", exp, gains, duration=0.05).info["loop"] == ("compiled" if on else "python")
    assert run_case("smc", "case_one", exp, gains, duration=0.05).info["loop"] == "python"
    exp_d, gains_d = load_paper_config(overrides={"command_delay": 1})
    assert run_case("adbsmc", "case_one", exp_d, gains_d, duration=0.05).info["loop"] == "python"
    before = compiled.set_enabled(False)
    try:
        assert run_case("adbsmc", "case_one", exp, gains, duration=0.05).info["loop"] == "python"
    finally:
        compiled.set_enabled(before)


@pytest.mark.skipif("not __import__('adbsmc_ros.core.compiled', fromlist=['x']).enabled("
                    "'adbsmc_ros.offline._loop_kernels')", reason="compiled path off")
@pytest.mark.parametrize("bad", ["nan_torque", "diverges"])
def test_a_cycle_the_loop_kernel_cannot_finish_raises_the_reference_error(paper_config, monkeypatch, bad):
    """A held disturbance that turns NaN at 0.3 s, or one so large the arm's speed leaves max_speed:
    the kernel stops at that cycle and run_case reruns the case on the reference loop, which raises its
    own error (the same error as without the kernel)."""
    from adbsmc_ros.offline import two_dof as o2

    exp, gains = paper_config
    real = o2.disturbance_for
    stops = []

    class Held:
        def table(self, t):
            x = np.zeros((t.size, 2))
            if bad == "nan_torque":
                x[300:] = np.nan
            else:
                x[300:] = 1e7
            return x

    def disturbance_for(case, exp, g):
        return real(case, exp, g)[0], Held()

    real_compiled = o2._run_loop_compiled

    def spy(*a, **k):
        out = real_compiled(*a, **k)
        stops.append(out is None)
        return out

    monkeypatch.setattr(o2, "disturbance_for", disturbance_for)
    monkeypatch.setattr(o2, "_run_loop_compiled", spy)
    err = ValueError if bad == "nan_torque" else SimulationDiverged
    with pytest.raises(err) as fast_err:
        o2.run_case("adbsmc", "case_one", exp, gains, duration=1.0)
    assert stops == [True]
    with pytest.raises(err) as ref_err:
        o2.run_case("adbsmc", "case_one", exp, gains, duration=1.0, loop_kernel=False)
    assert str(fast_err.value) == str(ref_err.value)
