"""The paper's 2-DOF study, offline: scenario config, closed loop, one RunResult per (controller, case).

Closed loop at ``control_dt`` with a zero-order hold: at t_k the controller reads (q_k, q̇_k) and the
reference, its torque is held while the plant integrates (RK4, ``n_substeps``) with the disturbance
ξ(t, q, q̇) evaluated at every stage. Recorded per sample: q, q̇, q_d, q̇_d, τ, ξ(t_k, q_k, q̇_k) and the
controller internals. ADBSMC without a command delay runs its whole loop in C (``_loop_kernels``), the same
numbers bit for bit as the loop of Python calls, which stays the reference and runs everything else
(docs/speed.md, "The offline loops in C").
"""
from __future__ import annotations

import time

import numpy as np

from adbsmc_ros.core import compiled
from adbsmc_ros.core.controllers import ADBSMC, CONTROLLERS, Reference, make_controller
from adbsmc_ros.core.disturbances import PaperW, RandomTorque, Step, Sum
from adbsmc_ros.core.models import ScaledModel, TwoLinkModel
from adbsmc_ros.core.params import (
    PER_JOINT,
    Param,
    ParameterError,
    Schema,
    config_path,
    load_param_file,
    require_keys_known,
    split_prefix,
)
from adbsmc_ros.core.references import PaperSinusoid
from adbsmc_ros.core.results import InternalsRecorder, RunResult
from sim_bridge.two_link_plant import PaperStateDisturbance, TwoDofPlant

__all__ = ["PAPER_SCHEMA", "CASES", "load_paper_config", "run_case"]

CASES = ("case_one", "case_two")
PAPER_CONTROLLERS = ("smc", "t2f_sfosmc", "aismc", "adbsmc")  # the order of Table 2

PAPER_SCHEMA = Schema(
    "paper_2dof",
    (
        Param("control_dt", float, 0.001, "s", "control period", lo=1e-5, hi=0.1),
        Param("n_substeps", int, 4, "", "RK4 sub-steps per control period", lo=1, hi=1000),
        Param("duration", float, 20.0, "s", "run length", lo=0.0, hi=3600.0, lo_open=True),
        Param("settle_from", float, 5.0, "s", "start of the settled-metrics window", lo=0.0),
        Param("q0", float, [1.0, 0.1], "rad", "initial joint positions", size=PER_JOINT),
        Param("dq0", float, [0.0, 0.1], "rad/s", "initial joint velocities", size=PER_JOINT),
        Param("plant_scale", float, 1.2, "", "true M, C, G = plant_scale x nominal model", lo=0.1, hi=10.0),
        Param("w_scale", float, 1.0, "", "scale of the paper's w(q)", lo=0.0, hi=100.0),
        Param("random_std", float, [0.5, 0.5], "N·m", "std of the random torque", lo=0.0, hi=1000.0, size=PER_JOINT),
        Param("random_bandwidth", float, 5.0, "Hz", "cut-off of the random torque", lo=0.0, hi=500.0, lo_open=True),
        Param("random_seed", int, 7, "", "seed of the random torque", lo=0, hi=2**31 - 1),
        Param("case_two_step", float, [15.0, 15.0], "N·m", "Case Two's added torque", lo=-1000.0, hi=1000.0, size=PER_JOINT),
        Param("case_two_t_on", float, 1.3, "s", "when Case Two's torque is added", lo=0.0),
        Param("observer_gain", str, "table1", "", "ADBSMC observer gain: table1 (adbsmc.X_inv as written), lmi "
              "(Eq. 18, adbsmc observer-gain) or bandwidth (observer_bandwidth·diag(M(q0)))",
              choices=("table1", "lmi", "bandwidth")),
        Param("observer_bandwidth", float, 50.0, "rad/s", "bandwidth of observer_gain: bandwidth", lo=0.0, hi=1e4,
              lo_open=True),
        Param("payload", float, 0.0, "kg", "point mass added at the tip of link 2 (plant only; campaign)", lo=0.0,
              hi=100.0),
        Param("mass_error", float, [0.0, 0.0], "", "relative link-mass error of the plant: m_i(1 + err_i) (campaign)",
              lo=-0.9, hi=10.0, size=PER_JOINT),
        Param("friction_scale", float, 0.0, "", "plant viscous + Coulomb friction, times 0.1 N·m·s/rad and 0.2 N·m "
              "(campaign; 0 = none, as the paper)", lo=0.0, hi=100.0),
        Param("command_delay", int, 0, "", "control periods between computing a torque and applying it (plant)",
              lo=0, hi=10),
    ),
)


def load_paper_config(path: str | None = None, overrides: dict | None = None):
    """(experiment Params, {controller: flat gains}) from a ROS 2 parameter file (default config/paper_2dof.yaml)."""
    flat = load_param_file(config_path(path or "paper_2dof"))
    flat.update(overrides or {})
    require_keys_known(flat, CONTROLLERS, PAPER_SCHEMA.names + ("controllers",), f"{path or 'paper_2dof.yaml'}")
    ctrl = flat.pop("controllers", list(PAPER_CONTROLLERS))
    if not isinstance(ctrl, (list, tuple)) or not ctrl:
        raise ParameterError("parameter 'controllers' must be a non-empty list of controller names")
    for c in ctrl:
        if c not in CONTROLLERS:
            raise ParameterError(f"parameter 'controllers' has unknown controller {c!r}; allowed: {', '.join(CONTROLLERS)}")
    exp = PAPER_SCHEMA.resolve({k: v for k, v in flat.items() if "." not in k}, n_joints=2, strict=True)
    exp = exp.replace(controllers=tuple(ctrl))
    gains = {name: split_prefix(flat, name) for name in CONTROLLERS}
    nominal = TwoLinkModel()
    if exp.observer_gain == "lmi":
        from adbsmc_ros.core.observer_gain import lmi_gain

        try:
            gains["adbsmc"]["X_inv"] = lmi_gain("twolink", nominal).tolist()
        except ValueError as exc:
            raise ParameterError(f"parameter 'observer_gain' = 'lmi': {exc}") from None
    elif exp.observer_gain == "bandwidth":
        from adbsmc_ros.core.observer_gain import observer_gain_from_bandwidth

        gains["adbsmc"]["X_inv"] = observer_gain_from_bandwidth(nominal, exp.q0, exp.observer_bandwidth).tolist()
    # validate every controller's gains now, so a bad value stops before any run
    for name in exp.controllers:
        make_controller(name, nominal, gains[name])
    return exp, gains


FRICTION_VISCOUS = 0.1   # N·m·s/rad at friction_scale = 1 (campaign; ours, the paper's plant has none)
FRICTION_COULOMB = 0.2   # N·m at friction_scale = 1
FRICTION_V0 = 0.01       # rad/s: tanh smoothing of the Coulomb term (keeps RK4 well-posed)


def plant_model_for(exp, nominal):
    """The true plant: link masses × (1 + mass_error), + payload on m2 (the tip point mass of the printed
    model), all of M, C, G × plant_scale; the controllers keep ``nominal``."""
    err = np.asarray(exp.mass_error, float)
    if exp.payload or np.any(err):
        p = nominal.params
        base = TwoLinkModel(m1=p.m1 * (1.0 + err[0]), m2=p.m2 * (1.0 + err[1]) + exp.payload, l1=p.l1, l2=p.l2,
                            J2=p.J2, g=p.g)
    else:
        base = nominal
    return ScaledModel(base, exp.plant_scale) if exp.plant_scale != 1.0 else base


def disturbance_for(case: str, exp, g: float):
    """(w, held): the state-dependent w(q) (acts continuously) and the time-only part (random torque,
    plus Case Two's step), sampled at each control instant and held over the period."""
    if case not in CASES:
        raise ParameterError(f"unknown scenario {case!r}; allowed: {', '.join(CASES)}")
    parts = [RandomTorque(exp.random_std, exp.random_bandwidth, exp.random_seed, exp.control_dt)]
    if case == "case_two":
        parts.append(Step(exp.case_two_step, exp.case_two_t_on))
    return PaperW(g=g, scale=exp.w_scale), Sum(parts)


def _run_loop(ctrl, plant, w_state, delay, tables, rec, internals, progress) -> None:
    """The closed loop, one Python call per part and cycle (the reference of the compiled loop)."""
    t_arr, q_d, dq_d, ddq_d, xi_held = tables
    N = len(t_arr)
    every = max(1, N // 20)
    pending = [np.zeros(2) for _ in range(delay)]
    kern = compiled.load("adbsmc_ros.core._kernels")
    rows = None if kern is None else kern.rows  # one call records a cycle (else numpy's rows)
    dsts = (rec["q"], rec["dq"], rec["tau"])
    step, add, plant_step, reference = ctrl.step, internals.add, plant.step, Reference.of
    for k, t in enumerate(t_arr.tolist()):
        q, dq = plant.q, plant.dq
        tau, diag = step(t, q, dq, reference(q_d[k], dq_d[k], ddq_d[k]))
        if rows is None or not rows(k, dsts, (q, dq, tau)):
            rec["q"][k], rec["dq"][k], rec["tau"][k] = q, dq, tau
        add(k, diag)
        if delay:
            pending.append(np.array(tau, dtype=float))
            tau_applied = pending.pop(0)
        else:
            tau_applied = tau
        plant_step(tau_applied + xi_held[k], w_state)
        if progress is not None and (k + 1) % every == 0:
            progress((k + 1) / N)


DIAG_LAYOUT = (("s", 2), ("h_hat", 0), ("K_hat", 3), ("xi_hat", 2))  # the loop kernel's diagnostics row


def _loop_kernel(ctrl, plant, w_state, delay):
    """The loop kernel when this run is the one it covers — ADBSMC on the compiled path with the nominal
    TwoLinkModel's compiled dynamics (robot without gravity of its own), the compiled plant with a
    PaperStateDisturbance, no command delay — else None (the reference loop)."""
    kern = compiled.load("adbsmc_ros.offline._loop_kernels")
    if (kern is None or type(ctrl) is not ADBSMC or not ctrl.compiled or ctrl.robot_adds_gravity or delay
            or type(ctrl.model) is not TwoLinkModel or ctrl.model._kern is None or not plant.compiled
            or type(w_state) is not PaperStateDisturbance or plant.q.shape != (2,)
            or tuple(ctrl._diag) != tuple(name for name, _ in DIAG_LAYOUT)):
        return None
    obs = ctrl.observer
    if obs is not None and not (ctrl.state.observer is obs.state and obs.state.started):
        return None  # (reset() starts the observer: always so in run_case)
    return kern


def _run_loop_compiled(kern, ctrl, plant, w_state, tables, rec, progress):
    """The closed loop in C (``_loop_kernels.twolink_adbsmc``: the same C as the per-call kernels, in the
    order of :func:`_run_loop`), in ~20 calls for ``progress``; returns the internals, or None when a cycle
    did not finish (an input, the torque or the plant's torque not finite, the plant diverged)."""
    t_arr, q_d, dq_d, ddq_d, xi_held = tables
    N = len(t_arr)
    # dt of each step as Controller.step computes it (t − t_last) and e^(−ε dt) as ADBSMC computes it
    dts = np.zeros(N)
    dts[1:] = t_arr[1:] - t_arr[:-1]
    # (t_k = k control_dt: a few distinct dt, each computed as ADBSMC does, once)
    eps = ctrl.params.epsilon
    values, which = np.unique(dts, return_inverse=True)
    dec = np.array([np.exp(-eps * dt).tolist() if dt > 0.0 else [0.0, 0.0, 0.0] for dt in values.tolist()])[which]
    st, obs = ctrl.state, ctrl.observer
    z, xi = (obs.state.z, obs.state.xi_hat) if obs is not None else (np.zeros(2), np.zeros(2))
    S = np.concatenate([plant.q, plant.dq, st.K_hat, z, xi, np.zeros(2)]).astype(float)
    diag = np.empty((N, 8))
    every = max(1, N // 20)
    args = (dts, dec, np.ascontiguousarray(q_d), np.ascontiguousarray(dq_d), np.ascontiguousarray(ddq_d),
            np.ascontiguousarray(xi_held), ctrl.model._P, ctrl._consts, plant._P, w_state.kernel_terms(), S,
            rec["q"], rec["dq"], rec["tau"], diag, plant.physics_dt, plant.n_substeps, plant.max_speed,
            0 if obs is None else 1, False)
    k = 0
    while k < N:
        k1 = min(N, k + every)
        k, code = kern.twolink_adbsmc(k, k1, *args)
        if code:
            return None
        if progress is not None:
            progress(k / N)
    plant.reset(S[0:2], S[2:4], plant.t0)
    plant.k, plant.t = N, plant.t0 + N * plant.control_dt
    out, off = {}, 0
    for name, w in DIAG_LAYOUT:
        out[name] = np.array(diag[:, off]) if w == 0 else np.array(diag[:, off:off + w])
        off += max(w, 1)
    return out


def run_case(controller: str, case: str, exp, gains: dict, duration: float | None = None,
             reaching_sign: float = 1.0, progress=None, loop_kernel: bool = True) -> RunResult:
    """Run one controller on one case; returns the RunResult (``progress(fraction)`` is called ~20×;
    ``info`` holds the wall times of the set-up and of the stepping loop, ``setup_s`` and ``loop_s``, and
    ``loop``: ``compiled`` when the whole loop ran in C, else ``python``; ``loop_kernel=False`` keeps the
    loop of Python calls, the reference)."""
    wall0 = time.perf_counter()
    nominal = TwoLinkModel()
    plant_model = plant_model_for(exp, nominal)
    kwargs = {"reaching_sign": reaching_sign} if controller == "adbsmc" else {}
    ctrl = make_controller(controller, nominal, gains.get(controller, {}), **kwargs)
    plant = TwoDofPlant(plant_model, exp.control_dt, exp.n_substeps)
    w, held = disturbance_for(case, exp, nominal.g)
    fs = exp.friction_scale
    # w(q) acting continuously, with the plant-side joint friction (the controllers' model has none);
    # a PaperStateDisturbance, which the compiled plant evaluates itself
    w_state = PaperStateDisturbance(2.0 * w.g * w.scale, fs * FRICTION_VISCOUS, fs * FRICTION_COULOMB, FRICTION_V0,
                                    friction=fs > 0.0)
    delay = exp.command_delay
    ref = PaperSinusoid()
    T = exp.duration if duration is None else float(duration)
    N = int(round(T / exp.control_dt))
    n = 2
    q0, dq0 = np.array(exp.q0), np.array(exp.dq0)
    plant.reset(q0, dq0)
    ctrl.reset(0.0, q0, dq0)
    rec = {k: np.empty((N, n)) for k in ("q", "dq", "tau")}
    t_arr = np.arange(N) * exp.control_dt
    internals = InternalsRecorder(N)
    fast = _loop_kernel(ctrl, plant, w_state, delay) if loop_kernel else None
    wall1 = time.perf_counter()
    # what depends on time only, at every t_k at once (each row bit for bit what a call at t_k gives): the
    # reference and the held disturbance (part of the loop's time)
    q_d, dq_d, ddq_d = ref.table(t_arr)
    xi_held = held.table(t_arr)
    tables = (t_arr, q_d, dq_d, ddq_d, xi_held)
    if fast is not None:  # the whole loop in C; None when a cycle did not finish (its error comes from below)
        diag = _run_loop_compiled(fast, ctrl, plant, w_state, tables, rec, progress)
        if diag is None:
            plant.reset(q0, dq0)
            ctrl.reset(0.0, q0, dq0)
    if fast is None or diag is None:  # the reference: one Python call per part and cycle
        _run_loop(ctrl, plant, w_state, delay, tables, rec, internals, progress)
    # ξ(t_k, q_k, q̇_k) = w(q_k) + the held part, row by row as the loop would have summed them
    rec["xi"] = w.rows(rec["q"]) + xi_held
    rec["q_d"], rec["dq_d"] = q_d, dq_d
    wall2 = time.perf_counter()
    internals = internals.arrays() if fast is None or diag is None else diag
    # What the observer estimates with the nominal model: M̂q̈ + Ĉq̇ + Ĝ = (τ + ξ)/s, i.e. τ + ξ_L
    # with the lumped disturbance ξ_L = (ξ − (s − 1) τ) / s.
    sc = exp.plant_scale
    internals["xi_lumped"] = (rec["xi"] - (sc - 1.0) * rec["tau"]) / sc
    return RunResult(controller, case, nominal.joint_names, t_arr, rec["q"], rec["dq"], rec["q_d"], rec["dq_d"],
                     rec["tau"], rec["xi"], internals,
                     {"plant_scale": exp.plant_scale, "control_dt": exp.control_dt, "setup_s": wall1 - wall0,
                      "loop_s": wall2 - wall1, "loop": "python" if fast is None or diag is None else "compiled"})
