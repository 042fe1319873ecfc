"""The compiled path (C kernels, docs/speed.md) against the numpy code it replaces, which stays the reference.

Every object that has a compiled path is built twice — with the kernels and with
``compiled.set_enabled(False)`` — and both are driven with the same inputs; every output and every
piece of state is compared. Tolerance ``REL`` = 1e-12 relative to each quantity's largest magnitude
over the run (as test_lean_step): the kernels do the numpy code's operations in its order, except that
sums and matrix-vector products run left to right (numpy's BLAS blocks and fuses them its own way)
and the observer solves (M + dt X⁻¹) w = z − r by Cholesky instead of multiplying by Pinocchio's
computeMinverse — double round-off of a few dozen operations, amplified at most by cond(M) ≈ 1e3.
Decisions (branches, counters, errors) must be identical.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core import compiled
from adbsmc_ros.core.config import load_panda_setup
from adbsmc_ros.core.controllers import CONTROLLERS, Reference, make_controller
from adbsmc_ros.core.models import ScaledModel, TwoLinkModel

REL = 1e-12
N_STEPS = 300

KERNELS = ("adbsmc_ros.core._kernels", "adbsmc_ros.fci._fci_kernels", "sim_bridge._plant_kernels")


def test_the_kernels_are_built():
    """make venv builds them (setup.py, optional extensions): a missing one means a failed build, which
    would silently leave the package on its numpy path."""
    import os

    if os.environ.get(compiled.ENV, "1").strip() == "0":
        pytest.skip(f"{compiled.ENV}=0")
    for mod in KERNELS:
        assert compiled.enabled(mod), compiled.why_not(mod)


compiled_only = pytest.mark.skipif(not compiled.enabled(), reason=f"compiled path off: {compiled.why_not()}")


def both(build):
    """(compiled, numpy) instances from ``build()``."""
    fast = build()
    before = compiled.set_enabled(False)
    try:
        ref = build()
    finally:
        compiled.set_enabled(before)
    return fast, ref


class Worst:
    """Collects got/want series per quantity; ``check`` compares them at REL of each one's scale."""

    def __init__(self, name):
        self.name, self.got, self.want = name, {}, {}

    def add(self, key, got, want):
        self.got.setdefault(key, []).append(np.array(got, dtype=float))
        self.want.setdefault(key, []).append(np.array(want, dtype=float))

    def check(self, nonzero=()):
        for k in self.want:
            g, w = np.array(self.got[k]), np.array(self.want[k])
            scale = np.abs(w).max()
            if k in nonzero:
                assert scale > 0.0, f"{self.name}: {k} is identically zero: the comparison would prove nothing"
            assert_allclose(g, w, rtol=0, atol=REL * max(scale, 1e-300), err_msg=f"{self.name}: {k} (scale {scale:.3g})")


def trajectory(reference, n, steps, seed, variable_dt):
    """States off the reference (|e| on both sides of the boundary layers, ė of both signs), a constant
    or jittered period."""
    rng = np.random.default_rng(seed)
    dts = 1e-3 * (1.0 + (0.3 * rng.uniform(-1, 1, steps) if variable_dt else np.zeros(steps)))
    t = np.concatenate([[0.0], np.cumsum(dts[:-1])])
    out = []
    for k in range(steps):
        ref = reference(t[k])
        q = ref.q_d + 0.02 * np.sin(7.0 * t[k] + np.arange(n)) + 1e-3 * rng.standard_normal(n)
        dq = ref.dq_d + 0.3 * np.cos(5.0 * t[k] + 2.0 * np.arange(n)) + 1e-2 * rng.standard_normal(n)
        out.append((float(t[k]), q, dq, ref))
    return out


def drive(name, fast, ref, traj, clip):
    w = Worst(name)
    _, q0, dq0, _ = traj[0]
    fast.reset(0.0, q0, dq0)
    ref.reset(0.0, q0, dq0)
    for t, q, dq, r in traj:
        a, da = fast.step(t, q, dq, r)
        b, db = ref.step(t, q, dq, r)
        w.add("tau", a, b)
        assert set(da) == set(db), name
        for k in db:
            w.add(k, da[k], db[k])
        sent = np.clip(b, -clip, clip)  # a clamp the law does not know of
        fast.set_applied_torque(sent)
        ref.set_applied_torque(sent)
        w.add("tau_last", fast.state.tau_last, ref.state.tau_last)
    for key in ("K_hat", "integral", "s0", "hist"):
        if getattr(ref.state, key, None) is not None:
            w.add("state." + key, getattr(fast.state, key), getattr(ref.state, key))
    if getattr(ref, "observer", None) is not None:
        w.add("observer.z", fast.observer.state.z, ref.observer.state.z)
    w.check(nonzero=("tau",))
    return w


@pytest.fixture(scope="module")
def panda_setup():
    return load_panda_setup()


@compiled_only
@pytest.mark.parametrize("robot_adds_gravity", [True, False])
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_compiled_equals_numpy_on_the_panda(panda_model, panda_setup, name, robot_adds_gravity):
    fast, ref = both(lambda: make_controller(name, panda_model, panda_setup.gains[name],
                                             robot_adds_gravity=robot_adds_gravity))
    assert fast.compiled and not ref.compiled
    traj = trajectory(panda_setup.reference, 7, N_STEPS, seed=7, variable_dt=(name in ("adbsmc", "aismc")))
    w = drive(name, fast, ref, traj, clip=20.0)
    if name == "adbsmc":  # the run must exercise the observer and both fal branches
        assert np.abs(np.array(w.want["xi_hat"])).max() > 1e-3
        s = np.abs(np.array(w.want["s"]))
        assert (s < fast.params.delta).any() and (s > fast.params.delta).any()


@compiled_only
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_compiled_equals_numpy_on_the_2dof_and_a_scaled_model(paper_config, name):
    _, gains = paper_config
    from adbsmc_ros.core.references import PaperSinusoid

    g = gains.get(name) or ({"K": [50.0, 20.0], "D": [5.0, 2.0]} if "impedance" in name else {})  # none in the paper
    for model in (TwoLinkModel(), ScaledModel(TwoLinkModel(), 1.2)):
        fast, ref = both(lambda m=model: make_controller(name, m, g))
        assert fast.compiled
        traj = trajectory(PaperSinusoid(), 2, N_STEPS, seed=5, variable_dt=True)
        drive(f"{name} on {type(model).__name__}", fast, ref, traj, clip=50.0)


@compiled_only
def test_adbsmc_without_observer_and_with_the_printed_sign(panda_model, panda_setup):
    gains = {**panda_setup.gains["adbsmc"], "observer": False}
    for sign in (1.0, -1.0):
        fast, ref = both(lambda s=sign: make_controller("adbsmc", panda_model, gains, reaching_sign=s))
        drive(f"adbsmc observer off, sign {sign}", fast, ref,
              trajectory(panda_setup.reference, 7, 100, seed=2, variable_dt=False), clip=20.0)


@compiled_only
def test_bad_input_errors_and_state_are_those_of_the_numpy_path(panda_model, panda_setup):
    """NaN, a wrong shape, a (1,)-array that would broadcast, time going backwards: the same ValueError
    text from both paths, no state changed; lists and int arrays are converted as by the numpy path."""
    fast, ref = both(lambda: panda_setup.make_controller("adbsmc", panda_model))
    traj = trajectory(panda_setup.reference, 7, 6, seed=2, variable_dt=False)
    for c in (fast, ref):
        c.reset(0.0, traj[0][1], traj[0][2])
        for t, q, dq, r in traj[:3]:
            c.step(t, q, dq, r)
    t, q, dq, r = traj[3]
    bad_q = q.copy()
    bad_q[2] = math.nan
    cases = [(t, bad_q, dq, r), (t, q, dq[:1], r), (t, q, dq, Reference(r.q_d, r.dq_d, np.full(7, np.inf))),
             (t, q, dq, Reference(r.q_d[:1], r.dq_d, r.ddq_d)), (t, q[None, :], dq, r), (traj[1][0], q, dq, r)]
    for args in cases:
        msgs = []
        for c in (fast, ref):
            with pytest.raises(ValueError) as exc:
                c.step(*args)
            msgs.append(str(exc.value))
        assert msgs[0] == msgs[1]
    a, da = fast.step(t, list(q), tuple(dq), r)
    b, db = ref.step(t, list(q), tuple(dq), r)
    assert_allclose(a, b, rtol=0, atol=REL * np.abs(b).max())
    t, q, dq, r = traj[4]
    a, _ = fast.step(t, np.round(q * 0).astype(int), dq, r)
    b, _ = ref.step(t, np.round(q * 0).astype(int), dq, r)
    assert_allclose(a, b, rtol=0, atol=REL * np.abs(b).max())


@compiled_only
def test_non_finite_torque_raises_and_keeps_the_applied_torque(panda_model, panda_setup):
    """A law whose torque overflows: FloatingPointError from both paths; the first step's applied torque
    stays unset, as by the numpy path."""
    gains = {**panda_setup.gains["ctpd"], "Kp": [1e308] * 7}
    fast, ref = both(lambda: make_controller("ctpd", panda_model, gains))
    z = np.zeros(7)
    r = Reference(z + 10.0, z, z)  # K_p e overflows
    for c in (fast, ref):
        c.reset(0.0, z, z)
        with pytest.raises(FloatingPointError, match="non-finite torque"), np.errstate(over="ignore", invalid="ignore"):
            c.step(0.0, z, z, r)  # (numpy warns of the overflow on the way, the kernel does not)
        assert c.state.tau_last is None and c.state.t_last is None


@compiled_only
def test_set_applied_torque_checks_as_the_numpy_path(panda_model, panda_setup):
    fast, ref = both(lambda: panda_setup.make_controller("adbsmc", panda_model))
    traj = trajectory(panda_setup.reference, 7, 2, seed=1, variable_dt=False)
    for c in (fast, ref):
        with pytest.raises(RuntimeError, match="before the first step"):
            c.set_applied_torque(np.zeros(7))
        c.reset(0.0, traj[0][1], traj[0][2])
        c.step(*traj[0])
        for bad in (np.full(7, np.nan), np.zeros(6), np.zeros((1, 7))):
            with pytest.raises(ValueError, match="applied torque"):
                c.set_applied_torque(bad)
        c.set_applied_torque([1.0] * 7)
    assert_allclose(fast.state.tau_last, ref.state.tau_last, rtol=0, atol=0)


@compiled_only
def test_the_switch_builds_the_numpy_path():
    before = compiled.set_enabled(False)
    try:
        assert not compiled.enabled() and compiled.why_not() == "set_enabled(False)"
        assert not make_controller("smc", TwoLinkModel()).compiled
    finally:
        compiled.set_enabled(before)
    assert make_controller("smc", TwoLinkModel()).compiled


def test_the_environment_variable_turns_it_off():
    import os
    import subprocess
    import sys

    code = ("from adbsmc_ros.core import compiled; from adbsmc_ros.core.controllers import make_controller; "
            "from adbsmc_ros.core.models import TwoLinkModel; "
            "print(compiled.enabled(), make_controller('adbsmc', TwoLinkModel()).compiled, compiled.why_not())")
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, compiled.ENV: "0"},
                         capture_output=True, text=True, timeout=60, check=True).stdout.split()
    assert out == ["False", "False", f"{compiled.ENV}=0"]


@compiled_only
def test_kernels_refuse_wrong_buffers():
    """A kernel never writes outside a buffer: a wrong size, dtype or a read-only array is a TypeError."""
    k = compiled.load("adbsmc_ros.core._kernels")
    n = 2
    X, E, nle, G, C = np.zeros((5, n)), np.zeros(2 * n), np.zeros(n), np.zeros(n), np.zeros(2 * n)
    ok = k.impedance_law(X, E, 1, nle, G, C, np.zeros(n), np.zeros(n), np.zeros(n), False)
    assert ok is True
    with pytest.raises(TypeError, match="out"):
        k.impedance_law(X, E, 1, nle, G, C, np.zeros(n), np.zeros(n + 1), np.zeros(n), False)
    ro = np.zeros(n)
    ro.flags.writeable = False
    with pytest.raises(TypeError, match="tau_last"):
        k.impedance_law(X, E, 1, nle, G, C, np.zeros(n), np.zeros(n), ro, False)
    with pytest.raises(TypeError, match="C"):
        k.impedance_law(X, E, 1, nle, G, np.zeros(2 * n, dtype=np.float32), np.zeros(n), np.zeros(n), np.zeros(n), False)
    with pytest.raises(TypeError, match="arguments"):
        k.impedance_law(X, E)


@compiled_only
@pytest.mark.parametrize("tau_max", [None, (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)])
def test_smooth_start_compiled_equals_numpy(tau_max):
    """Commands that jump, exceed τ_max, are NaN, of the wrong size, lists; ramp-downs in between: the
    same outputs, flags and counters."""
    from adbsmc_ros.core.smooth_start import SmoothStart

    fast, ref = both(lambda: SmoothStart(7, 0.001, 900.0, tau_max=tau_max))
    assert fast.compiled and not ref.compiled
    rng = np.random.default_rng(3)
    w = Worst("smooth start")
    for k in range(N_STEPS):
        u = rng.uniform()
        cmd = 30.0 * rng.standard_normal(7) * (1.0 if u < 0.5 else 0.01)
        if u > 0.97:
            cmd[rng.integers(7)] = np.nan
        elif u > 0.95:
            cmd = cmd[:6]
        elif u > 0.93:
            cmd = list(cmd)
        elif u > 0.91:
            cmd = None
        if 0.88 < u <= 0.91:
            a, b = fast.ramp_down(), ref.ramp_down()
            fa = fb = None
        else:
            (a, fa), (b, fb) = fast.filter(cmd), ref.filter(cmd)
        assert fa == fb, k
        w.add("tau", a, b)
    w.check(nonzero=("tau",))
    sa, sb = fast.state, ref.state
    assert (sa.cycles, sa.clipped, sa.nonfinite, sa.limited) == (sb.cycles, sb.clipped, sb.nonfinite, sb.limited)
    assert sb.clipped > 10 and sb.nonfinite > 10 and (tau_max is None or sb.limited > 10)


def _fci_outputs_equal(a, b, k):
    for f in ("stopped", "mode", "errors", "new_errors", "command_ok", "commands_received", "rejected", "clamped",
              "rate_limited"):
        assert getattr(a, f) == getattr(b, f), (k, f, getattr(a, f), getattr(b, f))
    for f in ("tau_d", "joint_contact", "cartesian_contact"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f"cycle {k}: {f}")


@compiled_only
@pytest.mark.parametrize("rate_limiter", [False, True])
@pytest.mark.parametrize("reflex", [True, False])
def test_fci_rules_compiled_equal_numpy(rate_limiter, reflex):
    """Random cycles through every rule: small steps, jumps over τ̇_max·dt, commands over τ_max, NaN,
    wrong sizes, lists, no command; states over the limits and speeds, estimates over the reflex and
    contact thresholds, NaN states; recovery after each error. Every output field (bit for bit: the
    kernel does numpy's element-wise operations) and the final state equal."""
    from adbsmc_ros.fci.rules import FciRules

    params = {"rate_limiter": rate_limiter, "reflex": reflex}
    fast, ref = both(lambda: FciRules(params))
    assert fast.compiled and not ref.compiled
    taken = [0]
    kernel_cycle = fast._cycle_compiled

    def counted(*args):
        out = kernel_cycle(*args)
        taken[0] += out is not None
        return out

    fast._cycle_compiled = counted
    rng = np.random.default_rng(11)
    q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    cmd = np.zeros(7)
    seen = set()
    contacts = [0, 0]
    for k in range(3000):
        u = rng.uniform()
        if k % 400 < 100:
            cmd = cmd + 0.95                                # up to τ_max within the rate bound
        elif u < 0.6:
            cmd = cmd + rng.uniform(-0.9, 0.9, 7)           # within the rate bound
        elif u < 0.65:
            cmd = cmd + rng.uniform(-3.0, 3.0, 7)           # over it
        elif u < 0.67:
            cmd = np.sign(cmd) * 100.0                      # over τ_max at once
        command = cmd.copy()
        v = rng.uniform()
        if v < 0.02:
            command[3] = np.nan
        elif v < 0.04:
            command = command[:5]
        elif v < 0.06:
            command = list(command)
        elif v < 0.09:
            command = None
        q = q0 + 0.01 * rng.standard_normal(7)
        dq = 0.3 * rng.standard_normal(7)
        w = rng.uniform()
        if w < 0.005:
            q[1] = 3.0
        elif w < 0.01:
            dq[4] = 5.0
        elif w < 0.012:
            q[0] = np.nan
        x = rng.uniform()
        tau_hat = rng.uniform(-40.0, 40.0, 7) if x < 0.01 else rng.uniform(-20.0, 20.0, 7) if x < 0.3 \
            else rng.uniform(-1.0, 1.0, 7)                  # over the reflex, the contact thresholds, quiet
        x = rng.uniform()
        wrench = rng.uniform(-45.0, 45.0, 6) if x < 0.01 else rng.uniform(-32.0, 32.0, 6) if x < 0.3 \
            else rng.uniform(-1.0, 1.0, 6)
        if rng.uniform() < 0.1:
            tau_hat, wrench = None, None
        a = fast.cycle(command, q, dq, tau_hat, wrench)
        b = ref.cycle(command, q, dq, tau_hat, wrench)
        _fci_outputs_equal(a, b, k)
        seen.update(b.new_errors)
        contacts[0] += int(b.joint_contact.any())
        contacts[1] += int(b.cartesian_contact.any())
        if b.errors:
            cmd = np.zeros(7)
            ra, rb = fast.recover(), ref.recover()
            assert ra == rb
    sa, sb = fast.state, ref.state
    assert (sa.mode, sa.errors, sa.cycles, sa.commands_received, sa.rejected, sa.clamped, sa.rate_limited) == \
        (sb.mode, sb.errors, sb.cycles, sb.commands_received, sb.rejected, sb.clamped, sb.rate_limited)
    np.testing.assert_array_equal(sa.tau_sent, sb.tau_sent)
    np.testing.assert_array_equal(sa.tau_d, sb.tau_d)
    # the run went through the rules it claims to
    want = {"joint_position_limits_violation", "joint_velocity_violation", "command_not_finite"}
    want |= {"joint_reflex", "cartesian_reflex"} if reflex else set()
    want |= set() if rate_limiter else {"controller_torque_discontinuity"}
    assert want <= seen, seen
    assert sb.clamped > 10 and sb.commands_received > 100 and (not rate_limiter or sb.rate_limited > 10)
    assert contacts[0] > 100 and contacts[1] > 100
    assert taken[0] > 1000, f"the kernel ran only {taken[0]} of 3000 cycles"


@compiled_only
def test_fci_rules_bad_estimates_raise_as_the_numpy_path():
    from adbsmc_ros.fci.rules import FciRules

    fast, ref = both(FciRules)
    z = np.zeros(7)
    q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    for c in (fast, ref):
        c.cycle(z, q, z)  # running
        with pytest.raises(ValueError, match="tau_ext_hat"):
            c.cycle(z, q, z, np.zeros(6))
        with pytest.raises(ValueError, match="wrench_ext_hat"):
            c.cycle(z, q, z, np.zeros(7), np.zeros(7))
        with pytest.raises(ValueError, match="q and dq"):
            c.cycle(z, q[:6], z)
    assert fast.state.cycles == ref.state.cycles


@compiled_only
@pytest.mark.parametrize("friction", [True, False])
def test_panda_plant_compiled_equals_numpy(friction):
    """300 periods with varying torques (gravity plus a swing), a joint-space disturbance on some, a hand
    wrench on others, braked periods between: state and every readout equal."""
    from sim_bridge.panda_plant import PandaPlant

    fast, ref = both(lambda: PandaPlant({"friction": friction}))
    assert fast.compiled and not ref.compiled
    rng = np.random.default_rng(5)
    w = Worst(f"panda plant friction={friction}")
    for k in range(N_STEPS):
        tau = ref.gravity() + 5.0 * np.sin(0.02 * k + np.arange(7))
        tau_ext = 2.0 * rng.standard_normal(7) if k % 3 == 0 else None
        wrench = ("panda_hand", rng.uniform(-10, 10, 3), rng.uniform(-1, 1, 3)) if k % 5 == 1 else None
        for p in (fast, ref):
            if k % 50 == 49:
                p.step_braked(tau_ext, wrench)
            else:
                p.step(tau if k % 7 else list(tau), tau_ext=tau_ext, wrench=wrench)
        for name in ("q", "dq"):
            w.add(name, getattr(fast, name), getattr(ref, name))
        for name in ("tau_J", "external_torque_truth", "tau_ext_hat", "tau_ext_hat_raw", "wrench_ext_hat", "gravity"):
            w.add(name, getattr(fast, name)(), getattr(ref, name)())
    w.check(nonzero=("dq", "tau_J", "external_torque_truth", "tau_ext_hat", "wrench_ext_hat"))
    assert fast.t == ref.t


@compiled_only
def test_panda_plant_bad_input_and_divergence_as_the_numpy_path():
    from sim_bridge.panda_plant import PandaPlant, SimulationDiverged

    fast, ref = both(lambda: PandaPlant({"max_joint_speed": 5.0}))
    for p in (fast, ref):
        with pytest.raises(ValueError, match="tau must be finite"):
            p.step(np.full(7, np.nan))
        with pytest.raises(ValueError, match=r"tau must have shape \(7,\)"):
            p.step(np.zeros(6))
        with pytest.raises(ValueError, match="tau_ext must be finite"):
            p.step(p.gravity(), tau_ext=np.full(7, np.inf))
        with pytest.raises(SimulationDiverged, match="max \\|dq\\|"):
            for _ in range(200):
                p.step(p.gravity() + 80.0)
        with pytest.raises(SimulationDiverged, match="diverged earlier"):
            p.step(p.gravity())
    np.testing.assert_array_equal(fast.q, ref.q)


@compiled_only
@pytest.mark.parametrize("case", ["none", "paper_w", "paper_w_friction", "scaled"])
def test_two_dof_plant_compiled_equals_the_scalar_path(case):
    from sim_bridge.two_link_plant import PaperStateDisturbance, TwoDofPlant

    model = ScaledModel(ScaledModel(TwoLinkModel(), 1.2), 0.9) if case == "scaled" else TwoLinkModel()
    w = None if case in ("none", "scaled") else PaperStateDisturbance(2.0 * 9.8, 0.1, 0.2, 0.01,
                                                                       friction=case.endswith("friction"))
    fast, ref = both(lambda: TwoDofPlant(model, 0.001, 4))
    assert fast.compiled and not ref.compiled and ref.fast
    q0, dq0 = np.array([0.3, -0.2]), np.array([0.5, -1.0])
    fast.reset(q0, dq0)
    ref.reset(q0, dq0)
    out = Worst(f"2-DOF plant {case}")
    for k in range(N_STEPS):
        tau = np.array([20.0 * math.sin(0.01 * k), 5.0 * math.cos(0.013 * k)])
        fast.step(tau, w)
        ref.step(tau, w)
        out.add("q", fast.q, ref.q)
        out.add("dq", fast.dq, ref.dq)
    out.check(nonzero=("q", "dq"))
    assert fast.t == ref.t


@compiled_only
def test_two_dof_plant_divergence_and_other_disturbances():
    """A runaway torque: SimulationDiverged from both; a plain callable w keeps the scalar path."""
    from sim_bridge.two_link_plant import SimulationDiverged, TwoDofPlant

    fast, ref = both(lambda: TwoDofPlant(TwoLinkModel(), 0.001, 4, max_speed=50.0))
    for p in (fast, ref):
        with pytest.raises(SimulationDiverged, match="diverged"):
            for _ in range(2000):
                p.step(np.array([500.0, 500.0]))
    fast, ref = both(lambda: TwoDofPlant(TwoLinkModel(), 0.001, 4))
    w = lambda q, dq: np.array([0.3 * q[0], -0.1 * dq[1]])  # noqa: E731
    for _ in range(50):
        fast.step(np.array([1.0, 2.0]), w)
        ref.step(np.array([1.0, 2.0]), w)
    np.testing.assert_array_equal(fast.q, ref.q)


@compiled_only
@pytest.mark.parametrize("ramp", [1.0, 0.0])
def test_joint_sinusoid_compiled_is_bit_for_bit(ramp):
    """The reference the controllers follow (libm's sin and cos are numpy's): identical arrays, in the
    ramp and after it, at the configured amplitudes and at random ones."""
    from adbsmc_ros.core.references import JointSinusoid

    params = {"amplitude": [0.2, 0.2, 0.1, 0.0, 0.3, 0.0, 0.05], "phase": [0.3, -1.0, 0.0, 0.5, 0.0, 2.0, 0.0],
              "ramp": ramp, "period": 3.0}
    fast, ref = both(lambda: JointSinusoid(params))
    assert fast.compiled and not ref.compiled
    for t in np.concatenate([np.linspace(0.0, 3.0, 3001), [1e-9, 0.5 + 1e-12, 1234.5678]]):
        a, b = fast(t), ref(t)
        for g, w, nm in zip((a.q_d, a.dq_d, a.ddq_d), (b.q_d, b.dq_d, b.ddq_d), ("q_d", "dq_d", "ddq_d"), strict=True):
            assert g.dtype == w.dtype and g.shape == w.shape
            np.testing.assert_array_equal(g, w, err_msg=f"{nm} at t={t}")
    assert fast(1).q_d.tolist() == ref(1).q_d.tolist()  # an int time


@compiled_only
def test_two_link_dynamics_compiled_is_bit_for_bit():
    """TwoLinkModel.dynamics through the kernel equals its scalar Python, and a list input keeps Python."""
    fast, ref = both(lambda: TwoLinkModel(m1=1.3, l2=0.25, J2=4.0))
    assert fast._kern is not None and ref._kern is None
    rng = np.random.default_rng(9)
    for _ in range(500):
        q, dq = rng.uniform(-4, 4, 2), rng.uniform(-3, 3, 2)
        for a, b in zip(fast.dynamics(q, dq), ref.dynamics(q, dq), strict=True):
            assert a.shape == b.shape and a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
    for a, b in zip(fast.dynamics([0.1, 0.2], [0.3, 0.4]), ref.dynamics([0.1, 0.2], [0.3, 0.4]), strict=True):
        np.testing.assert_array_equal(a, b)
