"""Property-based tests (hypothesis): random states and parameters never put a non-finite or
out-of-bound torque on the arm.

* every controller's law, on random states and references, returns finite torques or raises one of
  the errors the pipeline catches (FloatingPointError, ValueError, LinAlgError) — never NaN silently;
* the controller node's pipeline (ControlLoop: checks, law, smooth start) turns ANY state — random,
  non-finite, wrong size, backwards stamps — into either a rejection or a finite command with
  |τ| ≤ τ_max and |Δτ| ≤ rate·dt;
* random gains inside their schema ranges build a controller (or a ParameterError naming the
  parameter) whose command through the pipeline obeys the same bounds;
* FciRules never hands MuJoCo a non-finite or out-of-bound torque, whatever it is sent, and the plant
  refuses a non-finite torque with ValueError instead of integrating it.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from adbsmc_ros.core.controllers import CONTROLLERS, Reference
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.smooth_start import PANDA_TAU_MAX as _TAU_MAX

N = 7
PANDA_TAU_MAX = np.array(_TAU_MAX)  # N·m
LAW_ERRORS = (FloatingPointError, ValueError, np.linalg.LinAlgError)  # what ControlLoop / offline catch
RATE = 900.0  # N·m/s, the node's default smooth-start rate
DT = 0.001
# one cycle may move each torque by RATE·DT; 1e-9 N·m of slack for the float subtraction
STEP_TOL = RATE * DT + 1e-9
# derandomize: the same examples every run (no flaky CI, no .hypothesis database)
PROFILE = settings(max_examples=20, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow,
                                                                          HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def model():
    from adbsmc_ros.core.models import PinocchioModel

    return PinocchioModel()


@pytest.fixture(scope="module")
def setup(model):
    from adbsmc_ros.core.config import load_panda_setup

    return load_panda_setup(None, model=model)


finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(np.nan), st.just(np.inf))


def vec(elements=finite, size=N):
    return st.lists(elements, min_size=size, max_size=size).map(np.array)


@st.composite
def states(draw, model):
    lo, hi = model.lower, model.upper
    u = draw(vec(st.floats(0.0, 1.0)))
    q = lo + u * (hi - lo)
    dq = draw(vec(st.floats(-3.0, 3.0)))
    return q, dq


@st.composite
def references(draw):
    return Reference(draw(vec(st.floats(-3.0, 3.0))), draw(vec(st.floats(-3.0, 3.0))),
                     draw(vec(st.floats(-20.0, 20.0))))


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_law_is_finite_or_raises_a_caught_error(name, model, setup):
    ctrl = setup.make_controller(name, model)

    @PROFILE
    @given(data=st.data())
    def run(data):
        q, dq = data.draw(states(model))
        ctrl.reset(0.0, q, dq)
        for k in range(data.draw(st.integers(1, 5))):
            q, dq = data.draw(states(model))
            try:
                tau, diag = ctrl.step(k * DT, q, dq, data.draw(references()))
            except LAW_ERRORS:
                return
            assert tau.shape == (N,) and np.all(np.isfinite(tau)), (name, tau)
            ctrl.set_applied_torque(np.clip(tau, -PANDA_TAU_MAX, PANDA_TAU_MAX))

    run()


def _loop(ctrl, setup, tau_max=PANDA_TAU_MAX):
    from adbsmc_ros.core.control_loop import ControlLoop

    return ControlLoop(ctrl, setup.reference, list(setup.joint_names), DT, RATE, 0.0, tau_max)


@st.composite
def raw_states(draw, model):
    """A JointState as the node may receive it: often valid, sometimes NaN/Inf, wrong sizes, odd stamps."""
    kind = draw(st.sampled_from(["valid", "valid", "valid", "nonfinite", "short", "backwards", "repeat"]))
    q, dq = draw(states(model))
    q, dq = list(q), list(dq)
    if kind == "nonfinite":
        i = draw(st.integers(0, N - 1))
        (q if draw(st.booleans()) else dq)[i] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    if kind == "short":
        q = q[:draw(st.integers(0, N - 1))]
    return kind, q, dq


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_the_node_pipeline_only_emits_bounded_finite_commands(name, model, setup):
    from adbsmc_ros.core.control_loop import StateRejected

    @PROFILE
    @given(seq=st.lists(raw_states(model), min_size=1, max_size=15))
    def run(seq):
        loop = _loop(setup.make_controller(name, model), setup)
        names = list(setup.joint_names)
        t_ns, last = 0, np.zeros(N)
        for kind, q, dq in seq:
            t_ns = {"backwards": t_ns - 1_000_000, "repeat": t_ns}.get(kind, t_ns + 1_000_000)
            try:
                tau, _ref, _internals = loop.answer(names, t_ns, q, dq)
            except StateRejected:
                continue
            assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= PANDA_TAU_MAX), tau
            assert np.all(np.abs(tau - last) <= STEP_TOL), (tau, last)
            last = tau.copy()

    run()


def _gain_strategy(prm, n=N):
    """Values inside a schema parameter's range (bounded to keep the law's numbers sane)."""
    lo = prm.lo if prm.lo is not None else -100.0
    hi = prm.hi if prm.hi is not None else lo + 100.0 if prm.lo is not None else 100.0
    hi = min(hi, lo + 1e3)
    if prm.kind is bool:
        el = st.booleans()
    elif prm.kind is int:
        el = st.integers(int(np.ceil(lo)), int(min(np.floor(hi), np.ceil(lo) + 500)))
    elif prm.kind is float:
        el = st.floats(lo, hi, exclude_min=prm.lo_open, exclude_max=prm.hi_open, allow_nan=False)
    else:
        return None
    if prm.size is None:
        return el
    size = n if prm.size == "n" else prm.size
    return st.lists(el, min_size=size, max_size=size)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_random_gains_build_a_valid_controller_or_a_named_error(name, model, setup):
    from adbsmc_ros.core.controllers import make_controller
    from adbsmc_ros.core.control_loop import StateRejected

    schema = CONTROLLERS[name].schema
    numeric = [p for p in schema.params if _gain_strategy(p) is not None]

    @PROFILE
    @given(data=st.data())
    def run(data):
        chosen = data.draw(st.lists(st.sampled_from(numeric), min_size=1, max_size=4, unique_by=lambda p: p.name))
        gains = dict(setup.gains[name])
        for p in chosen:
            gains[p.name] = data.draw(_gain_strategy(p))
        try:
            ctrl = make_controller(name, model, gains, robot_adds_gravity=True)
        except ParameterError as exc:  # a cross-parameter rule: the message names a parameter
            assert any(p.name in str(exc) for p in schema.params), str(exc)
            return
        loop = _loop(ctrl, setup)
        last = np.zeros(N)
        for k in range(5):
            q, dq = data.draw(states(model))
            # Extreme gains inside the schema ranges (hypothesis finds β ~ 1e-294) overflow the law to
            # ±inf with a RuntimeWarning; the pipeline then holds the last torque (SmoothStart rejects
            # the non-finite output), which is the property checked here — so the warning is not an error.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                try:
                    tau, _, _ = loop.answer(list(setup.joint_names), (k + 1) * 1_000_000, q, dq)
                except StateRejected:
                    continue
            assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= PANDA_TAU_MAX)
            assert np.all(np.abs(tau - last) <= STEP_TOL)
            last = tau.copy()

    run()


@PROFILE
@given(cmds=st.lists(st.one_of(st.none(), vec(anything), vec(st.floats(-1e6, 1e6)), vec(size=6),
                               st.just("garbage")), min_size=1, max_size=60),
       tau_hat=vec(st.floats(-50.0, 50.0)), limiter=st.booleans())
def test_fci_never_passes_a_non_finite_or_unbounded_torque(cmds, tau_hat, limiter):
    from adbsmc_ros.fci.rules import FciRules

    fci = FciRules({"rate_limiter": limiter})
    q = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
    prev = np.zeros(N)
    for cmd in cmds:
        out = fci.cycle(cmd, q, np.zeros(N), tau_hat, np.zeros(6))
        assert np.all(np.isfinite(out.tau_d)) and np.all(np.abs(out.tau_d) <= fci.params.tau_max)
        if not out.stopped and limiter:
            assert np.all(np.abs(out.tau_d - prev) <= 1.0 + 1e-9)  # τ̇_max·dt = 1 N·m
        prev = out.tau_d.copy()
        if out.errors:
            fci.recover()


def test_the_plant_refuses_non_finite_torque():
    from sim_bridge.panda_plant import PandaPlant

    plant = PandaPlant({"friction": False})
    q0 = plant.q.copy()
    for bad in (np.full(7, np.nan), np.array([0, 0, np.inf, 0, 0, 0, 0.0])):
        with pytest.raises(ValueError, match="finite"):
            plant.step(bad)
    assert np.array_equal(plant.q, q0)
