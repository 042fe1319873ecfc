"""The Panda experiment in one process, without ROS: the reference for the lockstep ROS graph.

The robot follows the setup (``robot: panda | fr3``, config/panda.yaml, config/fr3.yaml): the MuJoCo
plant is built from that robot's URDF (plant parameter ``robot``), FCI's limits and SmoothStart's τ_max
are the robot's (:mod:`adbsmc_ros.core.robots`). The FR3 URDF has no hand: the impact scenario's
default body ``panda_hand`` becomes ``fr3_link8`` (the flange, the same point).

One control cycle k, exactly as the lockstep graph runs it (bridge → controller → bridge)::

    t_k   = sim_time(k, control_dt)              # the float a ROS stamp (sec, nanosec) gives back
    q, dq = plant.q, plant.dq                    # state k (published by the bridge with stamp t_k)
    tau_ext, wrench = scenario.joint_torque(t_k, q, dq), scenario.wrench(t_k)   # held over [t_k, t_k+1)
    ref   = setup.reference(t_k)
    tau_c, diag = controller.step(t_k, q, dq, ref)     # the control law (commands exclude gravity)
    tau_cmd, _  = smooth.filter(tau_c)                 # SmoothStart: |τ| ≤ τ_max, first 0, |Δτ| ≤ 0.9 N·m per cycle
                                                       # (a failing law: smooth.ramp_down() towards 0 instead)
    controller.set_applied_torque(tau_cmd)             # the observer integrates with what was sent
    out   = fci.cycle(tau_cmd, q, dq, plant.tau_ext_hat(), plant.wrench_ext_hat())
    if out.stopped: plant.step_braked(tau_ext, wrench)
    else:           plant.step(out.tau_d + plant.gravity(), tau_ext=tau_ext, wrench=wrench)

Recorded per sample k: q, dq (state k), q_d, dq_d, ``tau`` = tau_cmd (the command as sent, without
gravity), ``xi`` = ``plant.external_torque_truth()`` read after the step, i.e. the external joint
torque applied over [t_k, t_k+1) (τ_ext + Jᵀ w + contacts; the bridge publishes it with state k+1),
and the controller internals (``xi_hat``, ``h_hat``, ``K_hat``, ``s`` …). ``internals["xi_lumped"]``
is what a model-based observer can see: ``xi`` minus the torque the nominal model lacks over the
period, τ_motor − τ_J = joint friction + rotor inertia B q̈, which the truth does not include. FCI counters, SmoothStart counters and
the wall time go to ``info``.
"""
from __future__ import annotations

import time

import numpy as np

from adbsmc_ros.core.models import PinocchioModel
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.results import InternalsRecorder, RunResult
from adbsmc_ros.core.smooth_start import PANDA_TAU_MAX, SmoothStart

from adbsmc_ros.core.scenarios import SCENARIOS, load_scenario, Scenario
from adbsmc_ros.core.config import load_panda_setup
from adbsmc_ros.core.timebase import sim_time

__all__ = ["sim_time", "run_offline", "RATE_MAX", "UNCERTAINTY_KEYS", "apply_link_mass_error"]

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


def _model():
    if "m" not in _MODEL:
        _MODEL["m"] = PinocchioModel()
    return _MODEL["m"]


def run_offline(controller: str, scenario: str | Scenario, duration: float | None = None, config: str | None = None,
                plant_params: dict | None = None, fci_params: dict | None = None, progress=None,
                setup=None, uncertainty: dict | None = None, command_delay_cycles: int = 0) -> RunResult:
    """Run ``controller`` on ``scenario`` for ``duration`` s (default: the scenario's) on the MuJoCo
    Panda behind FCI semantics; ``progress(fraction)`` is called ~20 times; ``uncertainty`` holds
    any of :data:`UNCERTAINTY_KEYS` (default: none). ``command_delay_cycles``: the command computed
    from state k reaches FCI at cycle k + that (mujoco_bridge's parameter of the same name: the
    ros2_control chain's extra cycle(s)); an uncertainty ``command_delay`` adds to it."""
    from adbsmc_ros.fci.rules import FciRules
    from sim_bridge.panda_plant import PandaPlant

    wall0 = time.perf_counter()
    setup = setup or load_panda_setup(config)
    robot = setup.robot.name if setup.robot is not None else "panda"
    if robot not in ("panda", "fr3"):
        raise ParameterError(f"the offline runner's MuJoCo plant exists for robot panda and fr3, not {robot!r}")
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise ParameterError(f"unknown scenario {scenario!r}; allowed: {', '.join(SCENARIOS)}")
        scenario = load_scenario(scenario)
        if robot == "fr3" and getattr(scenario.params, "impact_body", None) == "panda_hand":
            scenario = load_scenario(scenario.name, overrides={"impact_body": "fr3_link8"})
    dt = setup.control_dt
    if abs(scenario.sample_dt - dt) > 1e-15:
        raise ParameterError(f"scenario parameter 'sample_dt' = {scenario.sample_dt} must equal control_dt = {dt}")
    plant_params = dict(plant_params or {})
    fci_params = dict(fci_params or {})
    if plant_params.setdefault("robot", robot) != robot:
        raise ParameterError(f"plant_params['robot'] = {plant_params['robot']!r} contradicts the setup's robot {robot!r}")
    if robot != "panda":  # FCI's limits follow the robot (the Panda's are FCI_SCHEMA's defaults)
        for k in ("q_min", "q_max", "dq_max", "tau_max", "tau_rate_max"):
            v = getattr(setup.robot, k)
            fci_params.setdefault(k, list(v) if isinstance(v, tuple) else float(v))
    for name, d in (("plant_params", plant_params), ("fci_params", fci_params)):
        if "control_dt" in d and d["control_dt"] != dt:
            raise ParameterError(f"{name}['control_dt'] = {d['control_dt']} contradicts control_dt = {dt}")
        d["control_dt"] = dt
    ref0 = setup.reference(0.0)
    plant_params.setdefault("q0", ref0.q_d.tolist())
    unc = dict(uncertainty or {})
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
    model = setup.model if setup.model is not None else _model()
    ctrl = setup.make_controller(controller, model)
    plant = PandaPlant(plant_params)
    if "link_mass_error" in unc:
        apply_link_mass_error(plant, unc["link_mass_error"])
    fci = FciRules(fci_params)
    from sim_bridge.mujoco_backend import CommandDelay

    delay = CommandDelay(delay_cycles)  # commands on their way (the first ones are 0)
    tau_max = PANDA_TAU_MAX if robot == "panda" else np.asarray(setup.robot.tau_max, float)
    smooth = SmoothStart(model.n, dt, RATE_MAX, tau_max=tau_max)
    scenario.reset()
    T = scenario.duration if duration is None else float(duration)
    if not T > 0.0:
        raise ParameterError(f"duration must be > 0, got {T}")
    N = int(round(T / dt))
    n = model.n
    rec = {k: np.empty((N, n)) for k in ("q", "dq", "q_d", "dq_d", "tau", "xi", "xi_lumped")}
    t_arr = np.empty(N)
    internals = InternalsRecorder(N)
    errors_at = None
    every = max(1, N // 20)
    q, dq = plant.q, plant.dq
    ctrl.reset(sim_time(0, dt), q, dq)
    law_failures = 0
    tau_total = np.zeros(n)
    for k in range(N):
        t = sim_time(k, dt)
        q, dq = plant.q, plant.dq
        tau_ext = scenario.joint_torque(t, q, dq)
        wrench = scenario.wrench(t)
        ref = setup.reference(t)
        try:
            tau_c, diag = ctrl.step(t, q, dq, ref)
        except (FloatingPointError, ValueError, np.linalg.LinAlgError):
            tau_c, diag = None, {}
            law_failures += 1
        tau_cmd = smooth.filter(tau_c)[0] if tau_c is not None else smooth.ramp_down()
        if ctrl.state.G_last is not None:  # the observer integrates with what was sent, not the law's output
            ctrl.set_applied_torque(tau_cmd)
        out = fci.cycle(delay.push(tau_cmd), q, dq, plant.tau_ext_hat(), plant.wrench_ext_hat())
        if out.new_errors and errors_at is None:
            errors_at = {"t": t, "step": k, "errors": list(out.new_errors)}
        if out.stopped:
            plant.step_braked(tau_ext, wrench)
            tau_total[:] = 0.0
        else:
            np.add(out.tau_d, plant.gravity(), out=tau_total)
            plant.step(tau_total, tau_ext=tau_ext, wrench=wrench)
        t_arr[k] = t
        rec["q"][k], rec["dq"][k], rec["q_d"][k], rec["dq_d"][k], rec["tau"][k] = q, dq, ref.q_d, ref.dq_d, tau_cmd
        xi = plant.external_torque_truth()
        rec["xi"][k] = xi
        rec["xi_lumped"][k] = xi - (tau_total - plant.tau_J()) if not out.stopped else xi
        internals.add(k, diag)
        if progress is not None and (k + 1) % every == 0:
            progress((k + 1) / N)
    lumped = rec.pop("xi_lumped")
    internals = internals.arrays()
    internals["xi_lumped"] = lumped
    st = fci.state
    info = {
        "robot": robot,
        "control_dt": dt,
        "duration": N * dt,
        "scenario_params": scenario.params.to_plain(),
        "robot_adds_gravity": setup.robot_adds_gravity,
        "observer_rule": setup.observer_rule if controller == "adbsmc" else "",
        "mode": st.mode.name,
        "errors": list(st.errors),
        "first_error": errors_at,
        "commands_received": int(st.commands_received),
        "lost": 0,  # every cycle has its command offline (lost packets are the graph's: adbsmc_ros.fci.bridge_loop)
        "rejected": int(st.rejected),
        "clamped": int(st.clamped),
        "rate_limited": int(st.rate_limited),
        "smooth_clipped": int(smooth.state.clipped),
        "smooth_held": int(smooth.state.nonfinite),
        "smooth_limited": int(smooth.state.limited),
        "law_failures": law_failures,
        "command_delay_cycles": int(delay_cycles),
        "wall_s": time.perf_counter() - wall0,
        "uncertainty": {k: (np.asarray(v).tolist() if isinstance(v, (list, tuple, np.ndarray)) else v)
                        for k, v in unc.items()},
    }
    return RunResult(controller, scenario.name, tuple(setup.joint_names), t_arr, rec["q"], rec["dq"], rec["q_d"],
                     rec["dq_d"], rec["tau"], rec["xi"], internals, info)
