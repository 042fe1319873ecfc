"""The Panda experiment in one process: the lockstep ROS graph with the middleware taken out.

:func:`run_offline` builds what the graph's processes build — :class:`~adbsmc_ros.core.injection.Injection`
(the injector node), :class:`~adbsmc_ros.core.control_loop.ControlLoop` (the controller node) and
:class:`~sim_bridge.mujoco_backend.MujocoBackend` (the bridge's robot: plant, FCI rules, delay line) —
and drives them per control cycle k in the lockstep order: ``read`` state k; the disturbance answering
it, through the bridge's input checks, into ``set_disturbance_torque/wrench``; the command answering
it; ``write`` (FCI rules, gravity, one plant period). No step of either pipeline is repeated here, so
a lockstep graph run equals an offline run by construction (tested bit for bit). Returns a
:class:`~adbsmc_ros.core.results.RunResult`: q, q̇ of state k, q_d, q̇_d, ``tau`` as sent, ``xi`` the
external-torque truth over [t_k, t_k+1), the law's internals and ``xi_lumped``; FCI, smooth-start and
law counters and the wall times (``setup_s``, ``loop_s``, ``wall_s``) in ``info``. A
:class:`PlantCache` keeps one backend between runs whose MuJoCo model is the same (a campaign
worker); a reset run equals a fresh one bit for bit. docs/panda_experiments.md.
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core import compiled
from adbsmc_ros.core.config import load_panda_setup
from adbsmc_ros.core.control_loop import ControlLoop
from adbsmc_ros.core.injection import Injection
from adbsmc_ros.core.models import PinocchioModel
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.results import InternalsRecorder, RunResult
from adbsmc_ros.core.scenarios import SCENARIOS, Scenario, load_scenario
from adbsmc_ros.core.timebase import sim_time, sim_times

__all__ = ["sim_time", "run_offline", "RATE_MAX", "UNCERTAINTY_KEYS", "apply_link_mass_error", "build_backend",
           "PlantCache", "worker_plants"]

#: Model-uncertainty knobs of :func:`run_offline` (the plant carries them; the controllers' model and
#: FCI's gravity model stay nominal): ``payload`` [kg] on the flange (5 cm out, the plant's
#: ``payload_mass``), ``friction_scale`` (× the Gaz friction φ1 of every joint), ``link_mass_error``
#: (7 relative errors, links 1–7: mass and inertia × (1 + err)), ``command_delay`` (control cycles
#: between computing a command and FCI receiving it).
UNCERTAINTY_KEYS = ("payload", "friction_scale", "link_mass_error", "command_delay")

RATE_MAX = 0.9 * 1000.0  # N·m/s: SmoothStart's bound, 10 % under FCI's τ̇_max


_MODEL = {}


def apply_link_mass_error(plant, errors) -> None:
    """Scale mass and rotational inertia of ``panda_link1`` … ``panda_link7`` (FR3: ``fr3_link1..7``) in the
    plant's TRUE MuJoCo model by (1 + errors[i]) (the nominal model, which gives FCI's gravity, is left alone)."""
    import mujoco

    errors = np.asarray(errors, dtype=float)
    if errors.shape != (7,) or not np.all(np.isfinite(errors)) or np.any(errors <= -1.0):
        raise ParameterError(f"link_mass_error must be 7 finite values > -1, got {errors!r}")
    m = plant.model
    for i, err in enumerate(errors, start=1):
        body = f"{getattr(plant, 'robot', 'panda')}_link{i}"
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise ParameterError(f"body {body} not in the plant model")
        m.body_mass[bid] *= 1.0 + err
        m.body_inertia[bid] *= 1.0 + err
    d = plant.data
    qpos, qvel = d.qpos.copy(), d.qvel.copy()
    mujoco.mj_setConst(m, d)  # derived constants (subtree masses); it moves the state to qpos0: put it back
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)


def build_backend(params: dict, link_mass_error=None):
    """A new :class:`~sim_bridge.mujoco_backend.MujocoBackend` of ``params`` (plant, FCI and delay
    parameters in one dict), its true model carrying ``link_mass_error`` (None: none)."""
    from sim_bridge.mujoco_backend import MujocoBackend

    backend = MujocoBackend(params)
    if link_mass_error is not None:
        apply_link_mass_error(backend.plant, link_mass_error)
    return backend


class PlantCache:
    """One backend kept between offline runs in a process (a campaign worker builds its plant once).

    :meth:`backend` resets the kept one (:meth:`~sim_bridge.mujoco_backend.MujocoBackend.reset`) when the
    run's MuJoCo model is the kept one's — the same parameters apart from ``MujocoBackend.RESETTABLE``
    (q0, friction φ1, command delay) and the same link-mass error — and builds a new one otherwise
    (payload, link masses, armature, robot, FCI limits …). ``built`` and ``reused`` count the two.
    """

    def __init__(self):
        self._key: str | None = None
        self._backend = None
        self.built = 0
        self.reused = 0

    def backend(self, params: dict, link_mass_error=None):
        from sim_bridge.mujoco_backend import MujocoBackend
        from sim_bridge.panda_plant import PLANT_SCHEMA

        plain = lambda v: np.asarray(v).tolist() if isinstance(v, (list, tuple, np.ndarray)) else v  # noqa: E731
        key = json.dumps({"params": {k: plain(v) for k, v in params.items() if k not in MujocoBackend.RESETTABLE},
                          "link_mass_error": None if link_mass_error is None else plain(link_mass_error)},
                         sort_keys=True)
        if key == self._key:
            self._backend.reset(q0=params.get("q0", PLANT_SCHEMA["q0"].default),
                                friction_phi1=params.get("friction_phi1", PLANT_SCHEMA["friction_phi1"].default),
                                command_delay_cycles=params.get("command_delay_cycles", 0))
            self.reused += 1
            return self._backend
        self._key, self._backend = None, None  # a failing build leaves nothing half-made behind
        self._backend = build_backend(params, link_mass_error)
        self._key = key
        self.built += 1
        return self._backend


_LOCAL = threading.local()


def worker_plants() -> PlantCache:
    """This thread's :class:`PlantCache` (a campaign worker process or a Dask worker thread)."""
    if not hasattr(_LOCAL, "plants"):
        _LOCAL.plants = PlantCache()
    return _LOCAL.plants


def _model():
    if "m" not in _MODEL:
        _MODEL["m"] = PinocchioModel()
    return _MODEL["m"]


def run_offline(controller: str, scenario: str | Scenario, duration: float | None = None, config: str | None = None,
                plant_params: dict | None = None, fci_params: dict | None = None, progress=None,
                setup=None, uncertainty: dict | None = None, command_delay_cycles: int = 0,
                plants: PlantCache | None = None) -> RunResult:
    """Run ``controller`` on ``scenario`` for ``duration`` s (default: the scenario's) on the MuJoCo
    Panda behind FCI semantics; ``progress(fraction)`` is called ~20 times; ``uncertainty`` holds
    any of :data:`UNCERTAINTY_KEYS` (default: none). ``command_delay_cycles``: the command computed
    from state k reaches FCI at cycle k + that (mujoco_bridge's parameter of the same name: the
    ros2_control chain's extra cycle(s)); an uncertainty ``command_delay`` adds to it. ``plants``: a
    :class:`PlantCache` to take the backend from (default: a new one).

    In steps: check the inputs (:func:`_checked_scenario`, :func:`_backend_params`, :func:`_plant_uncertainty`),
    build the graph's objects, run the cycles (:func:`_cycles`, into a :class:`_Record`), then the
    lumped disturbance and the counters (:func:`_info`)."""
    wall0 = time.perf_counter()
    setup = setup or load_panda_setup(config)
    robot = setup.robot.name if setup.robot is not None else "panda"
    if robot not in ("panda", "fr3"):
        raise ParameterError(f"the offline runner's MuJoCo plant exists for robot panda and fr3, not {robot!r}")
    scenario = _checked_scenario(scenario, robot)
    dt = setup.control_dt
    if abs(scenario.sample_dt - dt) > 1e-15:
        raise ParameterError(f"scenario parameter 'sample_dt' = {scenario.sample_dt} must equal control_dt = {dt}")
    plant_params, fci_params = _backend_params(plant_params, fci_params, dt, robot)
    ref0 = setup.reference(0.0)
    plant_params.setdefault("q0", ref0.q_d.tolist())
    unc = dict(uncertainty or {})
    delay_cycles = _plant_uncertainty(plant_params, unc, command_delay_cycles)
    T = scenario.duration if duration is None else float(duration)
    if not T > 0.0:
        raise ParameterError(f"duration must be > 0, got {T}")
    # the graph's objects: the bridge's robot (FCI's limits follow the robot: MujocoBackend's defaults),
    # the controller node's loop, the injector's cycle
    params = {**fci_params, **plant_params, "command_delay_cycles": delay_cycles}
    lme = unc.get("link_mass_error")
    backend = plants.backend(params, lme) if plants is not None else build_backend(params, lme)
    model = setup.model if setup.model is not None else _model()
    names = tuple(setup.joint_names)  # the state's names: the bridge publishes the controller's joint_names
    loop = ControlLoop(setup.make_controller(controller, model), setup.reference, names, dt, RATE_MAX, 0.0,
                       np.asarray(setup.robot.tau_max, float))
    inj = Injection(scenario, names)  # (resets the scenario)
    bodies = backend.body_names()
    N = int(round(T / dt))
    rec = _Record.empty(N, len(names))
    kern = compiled.load("adbsmc_ros.core._kernels")
    rows = None if kern is None else kern.rows  # the compiled path: one call per cycle, else numpy's rows
    internals = InternalsRecorder(N)
    wall1 = time.perf_counter()
    t_arr = sim_times(N, dt)  # t_k = sim_time(k, dt), bit for bit
    errors_at = _cycles(backend, loop, inj, names, bodies, scenario.name, t_arr, dt, rec, rows, internals, progress)
    wall2 = time.perf_counter()
    # ξ_lumped = ξ − (τ_motor − τ_J) (ξ while braked), element-wise as per cycle
    xi = rec.rec["xi"]
    lumped = xi - (rec.rec.pop("motor") - rec.rec.pop("tau_J"))
    lumped[rec.braked] = xi[rec.braked]
    internals = internals.arrays()
    internals["xi_lumped"] = lumped
    info = _info(backend, loop, setup, controller, robot, scenario, dt, N, errors_at, delay_cycles, unc,
                 (wall0, wall1, wall2))
    return RunResult(controller, scenario.name, names, t_arr, rec.q[:N], rec.dq[:N], rec.rec["q_d"],
                     rec.rec["dq_d"], rec.rec["tau"], rec.rec["xi"], internals, info)


def _checked_scenario(scenario: str | Scenario, robot: str) -> Scenario:
    """The scenario object of a name (the FR3's impact on its own flange link), or the one given."""
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise ParameterError(f"unknown scenario {scenario!r}; allowed: {', '.join(SCENARIOS)}")
        scenario = load_scenario(scenario)
        if robot == "fr3" and getattr(scenario.params, "impact_body", None) == "panda_hand":
            scenario = load_scenario(scenario.name, overrides={"impact_body": "fr3_link8"})
    return scenario


def _backend_params(plant_params: dict | None, fci_params: dict | None, dt: float, robot: str) -> tuple[dict, dict]:
    """Copies of the plant's and FCI's parameters, checked against the backend's schemas, with the setup's
    control_dt and robot."""
    from sim_bridge.mujoco_backend import BACKEND_SCHEMAS

    plant_params = dict(plant_params or {})
    fci_params = dict(fci_params or {})
    for name, d, schema in (("plant_params", plant_params, BACKEND_SCHEMAS["plant"]),
                            ("fci_params", fci_params, BACKEND_SCHEMAS["fci"])):
        unknown = sorted(set(d) - set(schema.names))
        if unknown:
            raise ParameterError(f"unknown {name} key(s) {unknown}; allowed: {', '.join(schema.names)}")
        if "control_dt" in d and d["control_dt"] != dt:
            raise ParameterError(f"{name}['control_dt'] = {d['control_dt']} contradicts control_dt = {dt}")
        d["control_dt"] = dt
    if plant_params.setdefault("robot", robot) != robot:
        raise ParameterError(f"plant_params['robot'] = {plant_params['robot']!r} contradicts the setup's robot {robot!r}")
    return plant_params, fci_params


def _plant_uncertainty(plant_params: dict, unc: dict, command_delay_cycles: int) -> int:
    """Checks ``unc`` (:data:`UNCERTAINTY_KEYS`), puts its payload and friction into ``plant_params``; returns
    the command delay in cycles, in all."""
    bad = sorted(set(unc) - set(UNCERTAINTY_KEYS))
    if bad:
        raise ParameterError(f"unknown uncertainty key(s) {bad}; allowed: {', '.join(UNCERTAINTY_KEYS)}")
    if unc.get("payload", 0.0):
        plant_params["payload_mass"] = float(unc["payload"])
    if "friction_scale" in unc:
        from sim_bridge.panda_plant import GAZ_PHI1

        fs = float(unc["friction_scale"])
        if not (np.isfinite(fs) and fs >= 0.0):
            raise ParameterError(f"friction_scale must be finite and >= 0, got {fs!r}")
        plant_params["friction_phi1"] = (fs * np.asarray(GAZ_PHI1, float)).tolist()
    delay_cycles = int(command_delay_cycles) + int(unc.get("command_delay", 0))
    if not 0 <= delay_cycles <= 10:
        raise ParameterError(f"command delay must be 0..10 cycles in all, got {delay_cycles}")
    return delay_cycles


@dataclass
class _Record:
    """An offline run's rows. Per row k: q, q̇ of state k (rows 1..N written after state k+1 is read: one row
    more), the reference, the command, the truth over [t_k, t_k+1), the motor torque held (None: braked)
    and τ_J of state k+1; ``dsts``: the row destinations in the order :func:`_cycles` fills them."""

    q: np.ndarray
    dq: np.ndarray
    rec: dict
    braked: np.ndarray
    dsts: tuple

    @classmethod
    def empty(cls, N: int, n: int) -> _Record:
        qbuf, dqbuf = np.empty((N + 1, n)), np.empty((N + 1, n))
        rec = {k: np.empty((N, n)) for k in ("q_d", "dq_d", "tau", "xi", "motor", "tau_J")}
        braked = np.zeros(N, dtype=bool)
        dsts = (qbuf[1:], dqbuf[1:], rec["q_d"], rec["dq_d"], rec["tau"], rec["xi"], rec["motor"], rec["tau_J"])
        return cls(q=qbuf, dq=dqbuf, rec=rec, braked=braked, dsts=dsts)


def _cycles(backend, loop, inj, names, bodies, scenario_name, t_arr, dt, rec: _Record, rows, internals,
            progress) -> dict | None:
    """The N control cycles in the lockstep order, into ``rec`` and ``internals``; returns the first FCI
    error (time, step, errors) or None."""
    from sim_bridge.inputs import InputRejected, check_disturbance_torque, check_wrench

    N, n = len(t_arr), len(names)
    dt_ns = int(round(dt * 1e9))
    no_motor = np.full(n, np.nan)
    dsts, braked = rec.dsts, rec.braked
    errors_at = None
    every = max(1, N // 20)
    st = backend.read()  # state 0
    rec.q[0], rec.dq[0] = st.q, st.dq
    answer_disturbance, set_tau, set_wrench = inj.answer, backend.set_disturbance_torque, backend.set_disturbance_wrench
    answer, write, read, truth, applied = (loop.answer, backend.write, backend.read, backend.external_torque_truth,
                                           backend.applied_torque)
    for k in range(N):
        t_ns = k * dt_ns
        # the injector answers state k; the bridge checks and holds what it gets
        tau_ext, wrench, _ = answer_disturbance(names, t_ns, st.q, st.dq)
        try:
            set_tau(check_disturbance_torque(tau_ext, n))
            set_wrench(None if wrench is None else check_wrench(*wrench, bodies))
        except InputRejected as exc:
            raise ParameterError(f"scenario {scenario_name!r} at t = {t_arr[k]:.3f} s: {exc} (the bridge ignores "
                                 f"such input; change the scenario)") from None
        # the controller node answers state k; the bridge's loop writes the command: one cycle
        tau, ref, _ = answer(names, t_ns, st.q, st.dq)
        new_errors = write(tau)
        if new_errors and errors_at is None:
            errors_at = {"t": float(t_arr[k]), "step": k, "errors": list(new_errors)}
        st = read()  # state k + 1, published with the truth of period k
        tau_motor = applied()  # None: the brakes held
        if tau_motor is None:
            braked[k] = True
            tau_motor = no_motor
        srcs = (st.q, st.dq, ref.q_d, ref.dq_d, tau, truth(), tau_motor, st.tau_J)
        if rows is None or not rows(k, dsts, srcs):
            for dst, src in zip(dsts, srcs):
                dst[k] = src
        internals.add(k, loop.diag)
        if progress is not None and (k + 1) % every == 0:
            progress((k + 1) / N)
    return errors_at


def _info(backend, loop, setup, controller, robot, scenario, dt, N, errors_at, delay_cycles, unc, walls) -> dict:
    """The run's ``info``: the setup, FCI's, smooth start's and the law's counters, the wall times."""
    wall0, wall1, wall2 = walls
    counters = backend.counters()
    sm = loop.smooth.state
    return {
        "robot": robot,
        "control_dt": dt,
        "duration": N * dt,
        "scenario_params": scenario.params.to_plain(),
        "robot_adds_gravity": setup.robot_adds_gravity,
        "observer_rule": setup.observer_rule if controller == "adbsmc" else "",
        "mode": backend.mode(),
        "errors": list(backend.errors()),
        "first_error": errors_at,
        "commands_received": counters["commands_received"],
        "lost": 0,  # every cycle has its command offline (lost packets are the graph's: adbsmc_ros.fci.bridge_loop)
        "rejected": counters["rejected"],
        "clamped": counters["clamped"],
        "rate_limited": counters["rate_limited"],
        "smooth_clipped": int(sm.clipped),
        "smooth_held": int(sm.nonfinite),
        "smooth_limited": int(sm.limited),
        "law_failures": int(loop.law_failures),
        "command_delay_cycles": int(delay_cycles),
        "setup_s": wall1 - wall0,
        "loop_s": wall2 - wall1,
        "wall_s": time.perf_counter() - wall0,
        "uncertainty": {k: (np.asarray(v).tolist() if isinstance(v, (list, tuple, np.ndarray)) else v)
                        for k, v in unc.items()},
    }
