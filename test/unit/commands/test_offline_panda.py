"""The Panda experiment offline: SmoothStart, scenarios and setup, the impact's ground truth, the
observer against the truth, FCI safety of every controller's gains, determinism, and compare.

Measured (offline, default plant: friction and rotor inertia on; seed 1): the impact's truth equals
Jᵀ F to 5e-5 N·m at a 3.3 N·m peak; ADBSMC's ξ̂ equals the ideal response of its design equation
dξ̂/dt = L (ξ − ξ̂) to the ground truth minus the torques the nominal model lacks (friction, rotor inertia) to
≤ 5.6e-3 N·m RMS; raw correlation of ξ̂ with the truth over the pulse window [3.1, 3.4) s: 0.48
(joint 1), 0.60 (joint 2) — the 50 ms pulse is short against the observer's 1/25.6 s slowest mode;
after the pulse the observer error is back to its pre-impact level (RMS 0.25/0.27 vs 0.21/0.28 N·m);
the impact's own effect on the joint-1/2 error (run minus its no-impact twin) peaks at 4.9e-4 rad at
3.158 s, falls below 10 % of that by 3.228 s and below 2.1e-5 rad from 3.3 s on; the total joint-1/2
error after 3.2 s stays below 5.9e-4 rad (the random part's level). (With the rotor inertia off the
same numbers were 0.55/0.73, 0.29/0.31 vs 0.27/0.32, 1.1e-5 and 4.7e-4.) The bounds below keep
≥ 20 % margin on each measured value.
"""
import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from adbsmc_ros.core.controllers import CONTROLLERS
from adbsmc_ros.core.observer_gain import observer_gain_from_bandwidth
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.smooth_start import SmoothStart
from adbsmc_ros.offline.panda import run_offline
from adbsmc_ros.core.timebase import sim_time, stamp_to_time, time_to_stamp
from adbsmc_ros.core.scenarios import SCENARIOS, load_scenario
from adbsmc_ros.core.config import load_panda_setup

DT = 0.001
STEP = 0.9 * 1000.0 * DT  # SmoothStart's bound per cycle [N·m]


# -- SmoothStart ----------------------------------------------------------------------------

def test_smooth_start_first_zero_and_rate_bound_on_a_step():
    ss = SmoothStart(7, DT)
    target = np.array([10.0, -10.0, 0.5, 0.0, 3.0, -0.2, 87.0])
    out0, flags = ss.filter(target)
    assert_array_equal(out0, np.zeros(7), err_msg="the first command must be exactly zero")
    assert flags["clipped"] and not flags["held"]
    prev, outs = out0, [out0]
    for _ in range(200):
        out, _ = ss.filter(target)
        assert np.all(np.abs(out - prev) <= STEP * (1 + 1e-12)), "rate bound violated"
        prev = out
        outs.append(out)
    assert_allclose(prev, target, err_msg="the output must reach a constant target")
    n_ramp = math.ceil(87.0 / STEP)
    assert_allclose(outs[n_ramp][6], 87.0)
    assert outs[n_ramp - 1][6] < 87.0


def test_smooth_start_never_emits_non_finite():
    ss = SmoothStart(7, DT)
    rng = np.random.default_rng(3)
    prev = None
    for k in range(300):
        x = rng.normal(0.0, 5.0, 7)
        if k % 7 == 3:
            x[rng.integers(7)] = np.nan
        if k % 11 == 5:
            x[0] = np.inf
        cmd = None if k % 13 == 6 else (x[:5] if k % 17 == 8 else x)
        out, flags = ss.filter(cmd)
        assert out.shape == (7,) and np.all(np.isfinite(out))
        bad = cmd is None or len(cmd) != 7 or not np.all(np.isfinite(cmd))
        assert flags["held"] == bad
        if bad:
            assert_array_equal(out, np.zeros(7) if prev is None else prev, err_msg="a bad command holds the last output")
        if prev is not None:
            assert np.all(np.abs(out - prev) <= STEP * (1 + 1e-12))
        prev = out
    assert ss.state.nonfinite > 0
    ss.reset()
    assert_array_equal(ss.filter(np.ones(7))[0], np.zeros(7))


def test_sim_time_through_stamp_split():
    for k in (0, 1, 999, 1000, 3100, 123456789):
        sec, nsec = time_to_stamp(k, DT)
        assert 0 <= nsec < 1_000_000_000 and sec * 1_000_000_000 + nsec == k * 1_000_000
        assert sim_time(k, DT) == stamp_to_time(sec, nsec) == sec + nsec * 1e-9
    assert sim_time(3100, DT) == 3.1


# -- scenarios and setup ----------------------------------------------------------------------

def test_scenarios_load_and_reset_identically():
    q, dq = np.array(load_panda_setup().reference_params.q0), np.zeros(7)
    for name in SCENARIOS:
        sc = load_scenario(name)
        assert sc.name == name and sc.duration == 8.0 and sc.settle_from == 1.0
        a = [sc.joint_torque(sim_time(k, DT), q, dq) for k in range(0, 5000, 7)]
        sc.reset()
        b = [sc.joint_torque(sim_time(k, DT), q, dq) for k in range(0, 5000, 7)]
        assert_array_equal(np.array(a), np.array(b), err_msg=f"{name}: reset must restart the sequence")
        assert np.array(a).shape[1] == 7
    step = load_scenario("joint_step", overrides={"random_std": [0.0] * 7})
    assert_array_equal(step.joint_torque(sim_time(3099, DT), q, dq), np.zeros(7))
    assert_array_equal(step.joint_torque(sim_time(3100, DT), q, dq), [2.0, 2.0, 0, 0, 0, 0, 0])
    imp = load_scenario("impact")
    assert imp.wrench(sim_time(3099, DT)) is None and imp.wrench(sim_time(3150, DT)) is None
    body, f, tq = imp.wrench(sim_time(3125, DT))
    assert body == "panda_hand"
    assert_allclose(np.linalg.norm(f), 10.0)
    assert_allclose(tq, 0.0)
    assert load_scenario("random").wrench(3.125) is None


def test_scenario_errors_name_the_problem():
    with pytest.raises(ParameterError, match="allowed: random, joint_step, impact, w_q"):
        load_scenario("earthquake")
    with pytest.raises(ParameterError, match="impact_force"):
        load_scenario("random", overrides={"impact_force": 5.0})
    with pytest.raises(ParameterError, match="random_std"):
        load_scenario("random", overrides={"random_std": [0.1, 0.1]})
    with pytest.raises(ParameterError, match="duration"):
        load_scenario("impact", overrides={"duration": -1.0})


def test_panda_setup(panda_model):
    s = load_panda_setup()
    assert s.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8)) and s.robot_adds_gravity
    assert set(s.gains) == set(CONTROLLERS)
    # the rule at start equals the numbers written in the yaml (rounded to 1e-4)
    rule = observer_gain_from_bandwidth(panda_model, s.reference_params.q0, 50.0)
    assert_allclose(s.gains["adbsmc"]["X_inv"], rule)
    fixed = load_panda_setup(overrides={"observer_bandwidth": 0.0})
    assert_allclose(fixed.gains["adbsmc"]["X_inv"], rule, atol=1e-4)
    for name in CONTROLLERS:
        assert s.make_controller(name, panda_model).name == name
    with pytest.raises(ParameterError, match="unknown controller 'pid'"):
        s.make_controller("pid", panda_model)
    with pytest.raises(ParameterError, match="adbsmc.alpha"):
        load_panda_setup(overrides={"adbsmc.alpha": [1.0, 2.0]})
    with pytest.raises(ParameterError, match="smc.gain"):
        load_panda_setup(overrides={"smc.gain": 1.0})
    with pytest.raises(ParameterError, match="observer_bandwidth"):
        load_panda_setup(overrides={"observer_bandwidth": -1.0})
    ref = s.reference(0.0)
    assert_allclose(ref.q_d, s.reference_params.q0)
    assert_allclose(ref.dq_d, 0.0)


# -- closed loop --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def impact_run():
    sc = load_scenario("impact", overrides={"duration": 4.5})
    return sc, run_offline("adbsmc", sc)


def test_impact_truth_is_jacobian_transpose_force(impact_run, panda_model):
    """Ground truth minus the joint-space part = Jᵀ F of the panda_hand frame (its origin is the body
    origin, where the plant applies the force); at the pulse's peak, to 1e-3 N·m (measured 5e-5)."""
    sc, r = impact_run
    fresh = load_scenario("impact")
    p = sc.params
    k_peak = int(round((p.impact_t_on + p.impact_duration / 2) / DT))
    for k in (k_peak - 10, k_peak, k_peak + 10):
        _, F, T = fresh.wrench(r.t[k])
        J = panda_model.frame_jacobian("panda_hand", r.q[k])
        expected = J[:3].T @ F + J[3:].T @ T
        got = r.xi[k] - fresh.joint_torque(r.t[k], r.q[k], r.dq[k])
        assert_allclose(got, expected, atol=1e-3, err_msg=f"truth != J^T F at step {k}")
    assert np.abs(expected[:2]).min() > 1.0, "the impact must load joints 1 and 2"


def test_observer_follows_ground_truth_under_impact(impact_run, panda_model):
    sc, r = impact_run
    t, xh, xl = r.t, r.internals["xi_hat"], r.internals["xi_lumped"]
    # 1) the estimate is the design equation's response to the truth: dξ̂/dt = L(q)(ξ − ξ̂), implicit Euler
    X_inv = np.array(load_panda_setup().gains["adbsmc"]["X_inv"])
    ideal = np.zeros_like(xl)
    eye = np.eye(7)
    for k in range(1, t.size):
        L = X_inv[:, None] * np.linalg.inv(panda_model.mass_matrix(r.q[k]))
        ideal[k] = np.linalg.solve(eye + DT * L, ideal[k - 1] + DT * (L @ xl[k - 1]))
    w = t >= 1.0
    rms = np.sqrt(np.mean((xh[w] - ideal[w]) ** 2, axis=0))
    assert np.all(rms < 0.02), f"observer vs ideal response RMS {rms} N·m"
    for j in (0, 1):
        assert np.corrcoef(xh[w, j], ideal[w, j])[0, 1] > 0.999
    # 2) raw correlation with the truth over the pulse window (measured 0.48, 0.60)
    m = (t >= 3.1) & (t < 3.4)
    corr = [np.corrcoef(xh[m, j], r.xi[m, j])[0, 1] for j in (0, 1)]
    assert corr[0] > 0.38 and corr[1] > 0.48, f"correlation with the truth in the pulse window: {corr}"
    # 3) after the pulse the estimation error is back to its pre-impact level
    pre, post = (t >= 1.0) & (t < 3.1), t >= 3.3
    err_pre = np.sqrt(np.mean((xh[pre, :2] - xl[pre, :2]) ** 2, axis=0))
    err_post = np.sqrt(np.mean((xh[post, :2] - xl[post, :2]) ** 2, axis=0))
    # measured ratios 1.18 / 0.96: "back to its level" within 1.5x
    assert np.all(err_post < 1.5 * err_pre), f"observer error after the pulse {err_post} vs before {err_pre}"
    # 4) tracking: the impact's own effect (this run minus the same run without the force) peaks at
    #    4.9e-4 rad (joint 1, 3.158 s) and is below 5e-5 rad from 3.3 s on (measured 2.1e-5); the total
    #    error stays below 8e-4 rad after 3.2 s (measured 5.9e-4, the random part's level)
    twin = run_offline("adbsmc", load_scenario("impact", overrides={"duration": 4.5, "impact_force": 0.0}))
    d = np.abs(r.e[:, :2] - twin.e[:, :2])
    assert d.max() > 2e-4, f"the impact must be visible in the tracking error: {d.max()} rad"
    assert d[t >= 3.3].max() < 5e-5, f"impact response after 3.3 s: {d[t >= 3.3].max()} rad"
    assert np.abs(r.e[t >= 3.2, :2]).max() < 8e-4
    assert r.info["errors"] == []


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_every_controller_is_fci_safe_on_random(controller):
    """3 s of 'random': no FCI error (no discontinuity, no limit violation), no clamping, nothing
    non-finite; the SmoothStart rate clip is (almost) never needed, except libfranka's impedance
    gains on joint 7 of this armature-free plant (D7/M77 ≈ 2200 1/s > 2/dt: a limit cycle held by the clip)."""
    r = run_offline(controller, "random", duration=3.0)
    info = r.info
    assert info["errors"] == [] and info["mode"] == "Move", info
    assert info["clamped"] == 0 and info["smooth_held"] == 0 and info["law_failures"] == 0
    assert info["lost"] == 0 and info["rejected"] == 0
    assert_array_equal(r.tau[0], np.zeros(7))
    dtau = np.abs(np.diff(r.tau, axis=0))
    assert dtau.max() <= STEP * (1 + 1e-9)
    if controller == "impedance":
        assert dtau[:, :6].max() < STEP, "only joint 7 may ride the rate clip"
    else:
        assert info["smooth_clipped"] <= 10, info["smooth_clipped"]
    assert np.sqrt(np.mean(r.e[:, :2] ** 2)) < 0.05


def test_two_offline_runs_are_bit_identical():
    a = run_offline("adbsmc", "impact", duration=1.0)
    b = run_offline("adbsmc", "impact", duration=1.0)
    for name in ("t", "q", "dq", "tau", "xi"):
        assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("xi_hat", "K_hat", "s"):
        assert_array_equal(a.internals[name], b.internals[name], err_msg=name)


TIMING = ("setup_s", "loop_s", "wall_s")  # wall-clock info: the only keys two equal runs may differ in


def _assert_runs_equal(a, b, what):
    for name in ("t", "q", "dq", "q_d", "dq_d", "tau", "xi"):
        assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{what}: {name}")
    assert set(a.internals) == set(b.internals), what
    for name in a.internals:
        assert_array_equal(a.internals[name], b.internals[name], err_msg=f"{what}: internals {name}")
    assert {k: v for k, v in a.info.items() if k not in TIMING} == {k: v for k, v in b.info.items() if k not in TIMING}


def test_a_reset_plant_runs_bit_for_bit_like_a_fresh_one():
    """PlantCache: a run on a reset backend (after a run that ended in an FCI reflex, with another friction
    and command delay) equals the same run on a freshly built backend, bit for bit; a payload or link-mass
    change builds a new backend, a friction or delay change does not."""
    from adbsmc_ros.offline.panda import PlantCache

    lme = [0.1, -0.1, 0.05, 0.0, 0.15, -0.2, 0.1]
    cache = PlantCache()
    knock = load_scenario("impact", overrides={"impact_t_on": 0.2, "impact_force": 300.0})
    first = run_offline("adbsmc", knock, duration=0.4, plants=cache,
                        uncertainty={"payload": 1.0, "friction_scale": 1.3, "link_mass_error": lme})
    assert first.info["errors"] == ["cartesian_reflex"], first.info["errors"]  # the kept backend ends stopped
    unc = {"payload": 1.0, "friction_scale": 0.6, "link_mass_error": lme, "command_delay": 1}
    step = lambda: load_scenario("joint_step", overrides={"random_std": [0.3] * 7})  # noqa: E731
    reused = run_offline("smc", step(), duration=0.5, plants=cache, uncertainty=unc)
    assert (cache.built, cache.reused) == (1, 1)
    _assert_runs_equal(reused, run_offline("smc", step(), duration=0.5, uncertainty=unc), "reset vs fresh")
    # knobs of the MuJoCo model rebuild; the others reset
    run_offline("smc", step(), duration=0.01, plants=cache, uncertainty=unc | {"payload": 1.5})
    assert (cache.built, cache.reused) == (2, 1)
    run_offline("smc", step(), duration=0.01, plants=cache, uncertainty=unc | {"payload": 1.5, "link_mass_error": [0.0] * 7})
    assert (cache.built, cache.reused) == (3, 1)
    run_offline("smc", step(), duration=0.01, plants=cache, uncertainty={"payload": 1.5, "link_mass_error": [0.0] * 7})
    assert (cache.built, cache.reused) == (3, 2)


@pytest.mark.parametrize("compiled_path", [True, False])
def test_the_record_is_what_the_nodes_objects_give(compiled_path):
    """The offline record against the graph's objects driven by hand (no offline code): a ControlLoop fed
    the recorded states answers the recorded commands with the recorded reference and internals, and a
    MujocoBackend fed those commands with the Injection's disturbances (through the bridge's input checks)
    reaches the recorded states, truth and ξ_lumped = ξ − (τ_motor − τ_J) — on the compiled path (one
    kernel call records a cycle) and on the numpy path (numpy's row assignments)."""
    from adbsmc_ros.core import compiled
    from adbsmc_ros.core.control_loop import ControlLoop
    from adbsmc_ros.core.injection import Injection
    from sim_bridge.inputs import check_disturbance_torque, check_wrench
    from sim_bridge.mujoco_backend import MujocoBackend

    before = compiled.set_enabled(compiled_path)
    try:
        sc = load_scenario("impact", overrides={"impact_t_on": 0.05, "impact_force": 20.0})
        r = run_offline("adbsmc", sc, duration=0.2)
        setup = load_panda_setup()
        names = setup.joint_names
        loop = ControlLoop(setup.make_controller("adbsmc", setup.model), setup.reference, names, DT, 900.0, 0.0)
        inj = Injection(load_scenario("impact", overrides={"impact_t_on": 0.05, "impact_force": 20.0}), names)
        backend = MujocoBackend({"q0": setup.reference(0.0).q_d.tolist()})
    finally:
        compiled.set_enabled(before)
    assert loop.compiled == compiled_path
    for k in range(r.t.size):
        st = backend.read()
        assert_array_equal(st.q, r.q[k], err_msg=f"state {k}")
        assert_array_equal(st.dq, r.dq[k], err_msg=f"velocity {k}")
        tau_ext, wrench, _ = inj.answer(names, k * 1_000_000, st.q, st.dq)
        backend.set_disturbance_torque(check_disturbance_torque(tau_ext))
        backend.set_disturbance_wrench(None if wrench is None else check_wrench(*wrench, backend.body_names()))
        tau, ref, _ = loop.answer(names, k * 1_000_000, st.q, st.dq)
        assert_array_equal(tau, r.tau[k], err_msg=f"command {k}")
        assert_array_equal(ref.q_d, r.q_d[k], err_msg=f"reference {k}")
        assert_array_equal(ref.dq_d, r.dq_d[k], err_msg=f"reference velocity {k}")
        for name, v in loop.diag.items():
            assert_array_equal(v, r.internals[name][k], err_msg=f"internals {name} {k}")
        backend.write(tau)
        xi = backend.external_torque_truth().copy()
        assert_array_equal(xi, r.xi[k], err_msg=f"truth {k}")
        motor = backend.applied_torque()
        lumped = xi if motor is None else xi - (motor - backend.read().tau_J)
        assert_array_equal(lumped, r.internals["xi_lumped"][k], err_msg=f"xi_lumped {k}")
    assert np.abs(r.xi[60, :2]).max() > 1.0  # the knock reached the joints
    assert set(r.internals) == set(loop.diag) | {"xi_lumped"}


def test_a_disturbance_the_bridge_rejects_stops_the_offline_run():
    """The bridge's input checks apply offline: a joint disturbance over disturbance_torque_max (1000 N·m)
    is a clear error naming the time, not a silently different run (no schema-valid scenario gets there:
    this one is patched)."""
    sc = load_scenario("random")
    own = sc.joint_torque
    sc.joint_torque = lambda t, q=None, dq=None: own(t, q, dq) + (2000.0 if t >= 0.005 else 0.0)
    with pytest.raises(ParameterError, match=r"t = 0\.005 s: .*exceeds disturbance_torque_max"):
        run_offline("smc", sc, duration=0.02)


def test_compare_writes_metrics_and_table(tmp_path):
    from adbsmc_ros.studies.compare import get_runner, run_compare

    out = tmp_path / "cmp"
    lines = []
    done = run_compare("random", duration=1.5, out=str(out), controllers=["smc", "adbsmc"], workers=2,
                       log=lines.append, plots_on=False)
    assert any("[2/2]" in ln for ln in lines)
    data = json.loads((out / "metrics.json").read_text())
    assert [m["controller"] for m in data] == ["smc", "adbsmc"]
    assert all(len(m["whole"]["rmse"]) == 7 and m["scenario"] == "random" for m in data)
    assert "| ADBSMC | 0.0029 |" in (out / "table.md").read_text() and done.table.startswith("# Table 3")
    assert [m["controller"] for m in done.metrics] == ["smc", "adbsmc"] and set(done.results) == {"smc", "adbsmc"}
    with pytest.raises(ParameterError):
        get_runner("bogus")
    with pytest.raises(ParameterError, match="duration"):
        run_compare("random", duration=0.5, out=str(out))
