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
from adbsmc_ros.core.controllers import CONTROLLERS, Reference, make_controller
from adbsmc_ros.core.models import ScaledModel, TwoLinkModel
from helpers.laws import trajectory
from adbsmc_ros.core.models import PANDA_ARM_JOINTS

REL = 1e-12
N_STEPS = 300

KERNELS = ("adbsmc_ros.core._kernels", "adbsmc_ros.fci._fci_kernels", "sim_bridge._plant_kernels",
           "adbsmc_ros.offline._loop_kernels")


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
    assert (sa.mode, sa.errors, sa.cycles, sa.commands_received, sa.rejected, sa.clamped, sa.rate_limited,
            sa.rate_limited_after_loss, sa.reused) == \
        (sb.mode, sb.errors, sb.cycles, sb.commands_received, sb.rejected, sb.clamped, sb.rate_limited,
         sb.rate_limited_after_loss, sb.reused)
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


# -- the per-cycle path around the laws (docs/speed.md, "The per-cycle Python") -------------------------
# These kernels copy and lay out values, and the disturbance kernels do the numpy code's element-wise
# operations: every comparison below is bit for bit (assert_array_equal), not REL.

PANDA_JOINTS = PANDA_ARM_JOINTS


def _state_forms(rng, q, dq):
    """The same state in every form a ControlLoop / Injection may get, with the names to go with it: the
    node's array.array('d') (in the joint order and permuted, with two extra joints), lists, float64
    arrays (contiguous and strided), float32 arrays, array.array('f'), tuples of names."""
    import array

    perm = rng.permutation(9)
    names9 = np.array(PANDA_JOINTS + ("panda_finger_joint1", "panda_finger_joint2"))[perm].tolist()
    q9, dq9 = np.concatenate([q, [0.01, 0.02]])[perm], np.concatenate([dq, [0.0, -0.1]])[perm]
    wide = np.zeros((2, 7))
    wide[0] = q
    strided_q, strided_dq = np.repeat(q, 2)[::2], np.repeat(dq, 2)[::2]
    return [
        (list(PANDA_JOINTS), array.array("d", q), array.array("d", dq)),
        (PANDA_JOINTS, q.copy(), dq.copy()),
        (names9, array.array("d", q9), array.array("d", dq9)),
        (tuple(names9), q9.tolist(), dq9.tolist()),
        (list(PANDA_JOINTS), strided_q, strided_dq),
        (list(PANDA_JOINTS), q.astype(np.float32), dq.astype(np.float32)),
        (list(PANDA_JOINTS), array.array("f", q), array.array("f", dq)),
    ]


@compiled_only
def test_control_loop_compiled_equals_numpy(panda_model, panda_setup):
    """Two ControlLoops on two compiled controllers, one loop with its kernels (gather, pack) and one
    without, fed the same states in every form (node messages, lists, strided, float32, permuted names
    with extra joints), non-finite, duplicate and stale states in between: the same commands, internals,
    rejections and messages, bit for bit."""
    from adbsmc_ros.core.control_loop import ControlLoop, StateRejected

    ctrl = [make_controller("adbsmc", panda_model, panda_setup.gains["adbsmc"]) for _ in range(2)]
    fast = ControlLoop(ctrl[0], panda_setup.reference, PANDA_JOINTS, 0.001, 900.0, 0.0)
    before = compiled.set_enabled(False)
    try:
        ref = ControlLoop(ctrl[1], panda_setup.reference, PANDA_JOINTS, 0.001, 900.0, 0.0)
    finally:
        compiled.set_enabled(before)
    assert fast.compiled and not ref.compiled and ctrl[1].compiled
    rng = np.random.default_rng(21)
    rejected = {"invalid": 0, "stale": 0, "duplicate": 0}
    for k in range(N_STEPS):
        r = panda_setup.reference(k * 1e-3)
        q = r.q_d + 0.01 * rng.standard_normal(7)
        dq = r.dq_d + 0.1 * rng.standard_normal(7)
        forms = _state_forms(rng, q, dq)
        names, pos, vel = forms[k % len(forms)]
        t_ns = k * 1_000_000
        u = rng.uniform()
        if u < 0.03:
            pos = np.array(pos, dtype=float)
            pos[rng.integers(len(pos))] = np.nan if u < 0.015 else np.inf
        elif u < 0.05:
            t_ns = max(0, t_ns - 2_000_000)  # stale (or the first stamp again)
        outs = []
        for loop in (fast, ref):
            try:
                outs.append(loop.answer(names, t_ns, pos, vel))
            except StateRejected as exc:
                outs.append((exc.kind, str(exc)))
        if isinstance(outs[1][0], str):
            assert outs[0] == outs[1], (k, outs)
            rejected[outs[1][0]] += 1
            continue
        (ta, ra, ia), (tb, rb, ib) = outs
        np.testing.assert_array_equal(ta, tb, err_msg=f"tau {k}")
        np.testing.assert_array_equal(ia, ib, err_msg=f"internals {k}")
        np.testing.assert_array_equal(ra.q_d, rb.q_d)
    assert fast.rejected == ref.rejected == rejected and rejected["invalid"] >= 3 and rejected["stale"] >= 2
    assert fast.answered == ref.answered > 250 and fast.labels == ref.labels


class _StubLaw:
    """A law that returns the diagnostics it is given (test double: what is under test is the loop's
    layout of them, not a law)."""

    def __init__(self, diags):
        from types import SimpleNamespace

        self.diags, self.n = iter(diags), 7
        self.state = SimpleNamespace(G_last=None)

    def reset(self, t0, q, dq):
        pass

    def step(self, t, q, dq, ref):
        d = next(self.diags)
        if d is None:
            raise FloatingPointError("a failing law")
        return np.full(7, 0.1), d


@compiled_only
@pytest.mark.parametrize("first", ["arrays", "odd"])
def test_control_loop_internals_layout_compiled_equals_numpy(panda_setup, first):
    """The internals of diagnostics that keep or break the first step's layout — a vector of the wrong
    size, None, a missing key, an int, a bool, a list, a float32 array, a 0-d array, a failed law ({} and
    the ramp-down), a key named like a head segment ('tau') — laid out alike (NaN where the numpy code
    puts NaN)."""
    from adbsmc_ros.core.control_loop import ControlLoop

    v7, v3 = np.arange(7.0), np.arange(3.0)
    base = {"s": v7, "h": 0.5, "K": v3}
    if first == "odd":
        base = {"s": v7, "h": 0.5, "K": v3, "tau": np.ones(7), "flag": True}
    diags = [base, {**base, "h": np.float64(0.25)}, {**base, "s": np.arange(6.0)}, {**base, "h": None},
             {k: v for k, v in base.items() if k != "K"}, {**base, "h": 3}, {**base, "h": False},
             {**base, "K": [1.0, 2.0, 3.0]}, {**base, "K": v3.astype(np.float32)}, {**base, "h": np.array(0.75)},
             None, {**base, "s": np.arange(14.0)[::2]}, base]
    loops = []
    for on in (True, False):
        before = compiled.set_enabled(on)
        try:
            loops.append(ControlLoop(_StubLaw(diags), panda_setup.reference, PANDA_JOINTS, 0.001, 900.0, 0.0))
        finally:
            compiled.set_enabled(before)
    q = panda_setup.reference(0.0).q_d
    for k in range(len(diags)):
        a, b = (loop.answer(PANDA_JOINTS, k * 1_000_000, q, np.zeros(7))[2] for loop in loops)
        np.testing.assert_array_equal(a, b, err_msg=f"step {k}")
    assert loops[0].labels == loops[1].labels


@compiled_only
def test_injection_compiled_equals_numpy():
    from adbsmc_ros.core.injection import Injection
    from adbsmc_ros.core.scenarios import load_scenario

    fast, ref = both(lambda: Injection(load_scenario("impact", overrides={"impact_t_on": 0.05}), PANDA_JOINTS))
    assert fast.compiled and not ref.compiled
    rng = np.random.default_rng(4)
    for k in range(200):
        q, dq = rng.uniform(-2, 2, 7), rng.uniform(-1, 1, 7)
        if k % 17 == 5:
            q[2] = np.nan
        for names, pos, vel in _state_forms(rng, q, dq):
            outs = []
            for inj in (fast, ref):
                try:
                    outs.append(inj.answer(names, k * 1_000_000, pos, vel))
                except ValueError as exc:
                    outs.append(str(exc))
            if isinstance(outs[1], str):
                assert outs[0] == outs[1]
                continue
            (ta, wa, qa), (tb, wb, qb) = outs
            np.testing.assert_array_equal(ta, tb)
            np.testing.assert_array_equal(qa, qb)
            assert (wa is None) == (wb is None)
            if wb is not None:
                assert wa[0] == wb[0]
                np.testing.assert_array_equal(wa[1], wb[1])
    q0 = fast.check(PANDA_JOINTS, np.zeros(7), np.zeros(7))[0]
    fast.check(PANDA_JOINTS, np.ones(7), np.ones(7))
    np.testing.assert_array_equal(q0, np.zeros(7))  # the q handed out is the caller's to keep


def _recorder_runs(diags, N):
    from adbsmc_ros.core.results import InternalsRecorder

    out = []
    for on in (True, False):
        before = compiled.set_enabled(on)
        try:
            rec = InternalsRecorder(N)
        finally:
            compiled.set_enabled(before)
        try:
            for k, d in enumerate(diags):
                rec.add(k, d)
            out.append(rec.arrays())
        except (ValueError, TypeError) as exc:
            out.append(type(exc))
    return out


@compiled_only
@pytest.mark.parametrize("case", ["steady", "new_key", "lost_key", "law_failed", "first_failed", "int", "matrix",
                                  "wrong_size", "zero_d", "short"])
def test_internals_recorder_compiled_equals_numpy(case):
    """The block (kernel) and the per-name arrays (numpy) give the same arrays — names, order, shapes,
    values — whether the dicts keep the first one's layout or break it at step 4, and the same error
    when numpy refuses a value."""
    N = 9
    rng = np.random.default_rng(8)

    def d(k):
        return {"s": rng.standard_normal(7), "h_hat": float(rng.standard_normal()), "K_hat": rng.standard_normal(3)}

    diags = [d(k) for k in range(N)]
    if case == "new_key":
        for k in range(4, N):
            diags[k]["extra"] = 1.5
    elif case == "lost_key":
        del diags[4]["K_hat"]
    elif case == "law_failed":
        diags[4] = {}
    elif case == "first_failed":
        diags[0] = {}
    elif case == "int":
        diags[4]["h_hat"] = 7
    elif case == "matrix":
        diags = [{**x, "M": rng.standard_normal((2, 2))} for x in diags]
    elif case == "wrong_size":
        diags[4]["s"] = np.zeros(6)
    elif case == "zero_d":
        diags[4]["h_hat"] = np.array(0.5)
    elif case == "short":
        diags = diags[:N - 2]
    a, b = _recorder_runs(diags, N)
    if isinstance(b, type):
        assert a is b
        return
    assert list(a) == list(b)
    for name in b:
        assert a[name].shape == b[name].shape and a[name].dtype == b[name].dtype, name
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    if case == "steady":
        assert set(b) == {"s", "h_hat", "K_hat"} and b["h_hat"].shape == (N,) and b["K_hat"].shape == (N, 3)
        from adbsmc_ros.core.results import InternalsRecorder

        rec = InternalsRecorder(N)
        for k, x in enumerate(diags):
            rec.add(k, x)
        assert rec._block is not None  # the kernel's block took every step


@compiled_only
def test_rows_kernel():
    k = compiled.load("adbsmc_ros.core._kernels")
    a, b = np.zeros((3, 7)), np.zeros((3, 2))
    assert k.rows(1, (a, b), (np.arange(7.0), np.array([5.0, 6.0])))
    np.testing.assert_array_equal(a[1], np.arange(7.0))
    np.testing.assert_array_equal(b[1], [5.0, 6.0])
    assert not a[0].any() and not a[2].any()
    for bad in ([1.0, 2.0], np.zeros(3), np.zeros(2, dtype=np.float32), np.zeros(4)[::2], None):
        assert k.rows(2, (a, b), (np.ones(7), bad)) is False
        assert not a[2].any()  # nothing written
    assert k.rows(3, (a, b), (np.ones(7), np.ones(2))) is False  # a row outside: the caller's numpy indexing
    ro = np.zeros((3, 2))
    ro.flags.writeable = False
    with pytest.raises(TypeError, match="dsts"):
        k.rows(0, (a, ro), (np.ones(7), np.ones(2)))
    with pytest.raises(TypeError, match="dsts"):
        k.rows(0, (np.zeros(7),), (np.ones(7),))


@compiled_only
def test_disturbance_tables_and_kernels_are_bit_for_bit():
    """RandomTorque's recursion in C and in numpy, its samples drawn in any order and grown over several
    blocks; ``table(t)`` of every time-only disturbance against its calls; PaperW.rows against its calls
    (both paths); PaperSinusoid.table against its calls; sim_times against sim_time."""
    from adbsmc_ros.core.disturbances import PaperW, Pulse, RandomTorque, Step, Sum, Zero
    from adbsmc_ros.core.references import PaperSinusoid
    from adbsmc_ros.core.timebase import sim_time, sim_times

    fast, ref = both(lambda: RandomTorque([0.5, 0.5, 0.1], 5.0, 11, 0.001))
    assert fast._kern is not None and ref._kern is None
    rng = np.random.default_rng(2)
    for t in np.concatenate([rng.uniform(0, 3.0, 200), [9.5, 0.0, 20.0], rng.uniform(0, 20.0, 200)]):
        np.testing.assert_array_equal(fast(t), ref(t))
    t = np.arange(25000) * 1e-3
    table = RandomTorque([0.5, 0.5], 5.0, 3, 0.001, t0=0.1).table(t)
    calls = RandomTorque([0.5, 0.5], 5.0, 3, 0.001, t0=0.1)
    np.testing.assert_array_equal(table, np.array([calls(x) for x in t]))
    assert not table[:100].any() and table[100:].std() > 0.3
    for make in (lambda: Sum([RandomTorque([0.5, 0.5], 5.0, 7, 0.001), Step([15.0, 15.0], 1.3)]),
                 lambda: Step([1.0, -2.0], 0.5, 2.0), lambda: Pulse([3.0, 1.0], 0.2, 0.05), lambda: Zero(2)):
        np.testing.assert_array_equal(make().table(t[:3000]), np.array([make()(x) for x in t[:3000]]))
    wf, wr = both(lambda: PaperW(9.81, 0.7))
    q = rng.uniform(-6, 6, (3000, 2))
    by_call = np.array([wr(None, x) for x in q])
    np.testing.assert_array_equal(wf.rows(q), by_call)
    np.testing.assert_array_equal(wr.rows(q), by_call)
    ps = PaperSinusoid()
    tab = ps.table(t)
    for i in range(0, t.size, 7):
        r = ps(t[i])
        for got, want in zip(tab, (r.q_d, r.dq_d, r.ddq_d)):
            np.testing.assert_array_equal(got[i], want)
    for dt in (0.001, 0.0017, 1 / 3000):
        np.testing.assert_array_equal(sim_times(50000, dt), [sim_time(k, dt) for k in range(50000)])


@compiled_only
def test_panda_plant_kept_with_new_friction_and_the_reused_wrench_kinematics():
    """A compiled plant given another friction φ1 steps bit for bit like one built with it (PlantCache
    keeps plants); the wrench estimate, which reuses the nominal model's kinematics when they are at this
    q already, equals one computed from scratch after a step, after gravity() at another q and after q
    was written directly."""
    from sim_bridge.panda_plant import GAZ_PHI1, PandaPlant

    phi1 = (1.7 * np.asarray(GAZ_PHI1)).tolist()
    kept, fresh = PandaPlant({}), PandaPlant({"friction_phi1": phi1})
    kept.set_friction_phi1(phi1)
    kept.reset()
    for k in range(200):
        tau = kept.gravity() + 3.0 * np.sin(0.05 * k + np.arange(7))
        for p in (kept, fresh):
            p.step(tau, tau_ext=np.full(7, 0.5) if k % 4 == 0 else None)
        np.testing.assert_array_equal(kept.dq, fresh.dq)
    np.testing.assert_array_equal(kept.tau_J(), fresh.tau_J())

    def from_scratch(p):
        other = PandaPlant({})
        other.data.qpos[:] = p.data.qpos
        other._tau_ext_hat[:] = p._tau_ext_hat
        return other.wrench_ext_hat()

    p = fresh
    assert np.abs(p.wrench_ext_hat()).max() > 0.0
    np.testing.assert_array_equal(p.wrench_ext_hat(), from_scratch(p))
    p.gravity(np.zeros(7))  # the nominal data moved to another q
    np.testing.assert_array_equal(p.wrench_ext_hat(), from_scratch(p))
    p.data.qpos[3] += 0.1  # the plant's q changed under it
    np.testing.assert_array_equal(p.wrench_ext_hat(), from_scratch(p))


def test_disturbance_input_checks_on_both_paths():
    """check_disturbance_torque with the kernel's max |τ| and with numpy's: the same values and errors."""
    from sim_bridge.inputs import InputRejected, check_disturbance_torque

    cases = [np.arange(7.0), [0.0] * 7, [], np.array([1.0, np.nan, 2000.0, 0, 0, 0, 0]),
             [0.0, np.inf, 0, 0, 0, 0, 0], [-np.inf] * 7, [0.0, 0, 0, 0, 0, 0, 1000.5], [1000.0] * 7, np.zeros(6),
             np.arange(7, dtype=np.float32), (3, 2, 1, 0, 0, 0, -999)]
    for on in (True, False):
        before = compiled.set_enabled(on)
        try:
            got = []
            for c in cases:
                try:
                    v = check_disturbance_torque(c)
                    got.append(None if v is None else v.tolist())
                except InputRejected as exc:
                    got.append(str(exc))
        finally:
            compiled.set_enabled(before)
        if on:
            first = got
    assert got == first
    assert "non-finite" in first[3] and "non-finite" in first[4] and "exceeds" in first[6] and first[7] == [1000.0] * 7


def test_reference_of_is_the_dataclass():
    import dataclasses

    a, b = Reference.of(np.zeros(2), np.ones(2), np.arange(2.0)), Reference(np.zeros(2), np.ones(2), np.arange(2.0))
    assert type(a) is Reference and [f.name for f in dataclasses.fields(a)] == ["q_d", "dq_d", "ddq_d"]
    for f in ("q_d", "dq_d", "ddq_d"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.q_d = np.ones(2)
    np.testing.assert_array_equal(dataclasses.replace(a, q_d=np.ones(2)).q_d, np.ones(2))


def test_disturbance_check_takes_a_received_cdr_view(monkeypatch):
    """The bridge's joint disturbance arrives as a view on a received CDR buffer: float64 values at
    offset 4 mod 8, not aligned. The check must read it exactly as an aligned copy, and reject a NaN in
    it; with the kernels built, through the kernel (which reads unaligned inputs: once a TypeError here
    stopped the bridge, then such views took the numpy path)."""
    from sim_bridge.inputs import InputRejected, check_disturbance_torque

    kern = compiled.load("sim_bridge._plant_kernels")
    seen = []
    if kern is not None:
        absmax = kern.absmax
        monkeypatch.setattr(kern, "absmax", lambda a: seen.append(a.flags.aligned) or absmax(a))
    values = np.array([0.5, -2.0, 0.0, 1e-300, -0.0, 3.25, 7.0])
    view = np.frombuffer(bytes(4) + values.tobytes(), dtype="<f8", count=7, offset=4)
    assert not view.flags.aligned
    np.testing.assert_array_equal(check_disturbance_torque(view), check_disturbance_torque(values.copy()))
    assert seen == ([False, True] if kern is not None else [])  # the view went to the kernel as it is
    bad = values.copy()
    bad[2] = np.nan
    with pytest.raises(InputRejected, match="non-finite"):
        check_disturbance_torque(np.frombuffer(bytes(4) + bad.tobytes(), dtype="<f8", count=7, offset=4))
    with pytest.raises(InputRejected, match="exceeds"):
        check_disturbance_torque(np.frombuffer(bytes(4) + (values * 1e4).tobytes(), dtype="<f8", count=7, offset=4))
