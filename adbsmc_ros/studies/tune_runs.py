"""``adbsmc tune``'s runs: one training or held-out run (:class:`TuneJob` → the campaign's metrics and the
time at the torque bound) and a trial's objective over its runs (feasibility: no failed run, no run at
the bound for longer than :data:`SATURATION_LIMIT_S`). docs/tuning.md.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.params import ParameterError

from adbsmc_ros.studies import campaign

SATURATION_LIMIT_S = 0.1    # s: a run with some |τ_i| ≥ SATURATION_LEVEL × bound for longer (in all) is infeasible
SATURATION_LEVEL = 0.99
TWOLINK_TAU_BOUND = 200.0   # N·m per joint, ours (the paper's arm has no actuator limit): ~4× the largest
                            # torque of the untuned controllers after the first second (46 N·m)


# -- one run ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TuneJob:
    """One training or held-out run.
    ``overrides``: the config overrides as sorted (key, value) pairs (hashable, the same on every worker)."""

    plant: str
    config: str | None
    controller: str
    overrides: tuple
    scenario: str
    seed: int
    duration: float
    settle_from: float


def run_tune_job(job: TuneJob) -> dict:
    """One run: a :class:`TuneJob` → the campaign's metrics + ``saturated_s`` (time with some |τ_i| at the
    bound) (pure). Not :func:`campaign.run_job <adbsmc_ros.studies.campaign.run_job>`: a trial's run loads its config with the
    suggested overrides (Panda, FR3 or 2-DOF), and a value the loader refuses is an infeasible trial."""
    plant, config, controller, scenario, seed = job.plant, job.config, job.controller, job.scenario, job.seed
    duration, settle_from, overrides = job.duration, job.settle_from, dict(job.overrides)
    unc = campaign.sample_uncertainty("twolink" if plant == "twolink" else "panda", seed)
    t0 = time.perf_counter()
    failed, info, r, dt = False, {}, None, 0.001
    try:
        if plant == "twolink":
            from adbsmc_ros.offline.two_dof import load_paper_config, run_case

            exp, gains = load_paper_config(config, overrides)
            exp = exp.replace(random_seed=int(seed), payload=unc["payload"], friction_scale=unc["friction_scale"],
                              mass_error=np.asarray(unc["mass_error"]), command_delay=unc["command_delay"])
            bound, dt = np.full(2, TWOLINK_TAU_BOUND), exp.control_dt
            try:
                r = run_case(controller, scenario, exp, gains, duration)
            except (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError) as exc:  # + SimulationDiverged
                if isinstance(exc, ParameterError):
                    raise
                failed, info = True, {"exception": repr(exc)}
        else:
            from adbsmc_ros.core.config import load_panda_setup
            from adbsmc_ros.core.scenarios import load_scenario
            from adbsmc_ros.core.smooth_start import PANDA_TAU_MAX

            from adbsmc_ros.offline.panda import run_offline

            setup = load_panda_setup(config or plant, overrides)
            robot = setup.robot.name if setup.robot is not None else "panda"
            bound = PANDA_TAU_MAX if robot == "panda" else np.asarray(setup.robot.tau_max, float)
            dt = setup.control_dt
            ov = {"seed": int(seed), "duration": float(duration)}
            if robot == "fr3" and scenario == "impact":
                ov["impact_body"] = "fr3_link8"
            scen = load_scenario(scenario, overrides=ov)
            try:
                r = run_offline(controller, scen, duration=duration, setup=setup, uncertainty=unc)
                failed = bool(r.info.get("errors"))
                info = {"errors": list(r.info.get("errors", [])), "law_failures": int(r.info.get("law_failures", 0))}
            except (RuntimeError, FloatingPointError, ValueError) as exc:
                if isinstance(exc, ParameterError):
                    raise
                failed, info = True, {"exception": repr(exc)}
    except ParameterError as exc:  # a suggested value the loader refuses: infeasible, said why
        failed, info, r = True, {"parameter_error": str(exc)}, None
    if r is None:
        m = campaign.run_metrics(None, np.array([[np.inf]]), None, settle_from, scenario, True)
        sat = float("inf")
    else:
        m = campaign.run_metrics(r.t, r.e[:, :2], r.tau[:, :2], settle_from, scenario, failed)
        at = np.abs(r.tau) >= SATURATION_LEVEL * np.asarray(bound, float)
        sat = float(np.count_nonzero(at.any(axis=1)) * dt)
    return {"plant": plant, "controller": controller, "scenario": scenario, "seed": int(seed), **m,
            "saturated_s": sat, "info": info, "wall_s": time.perf_counter() - t0}


def objective_of(rows, weight: float) -> dict:
    """Mean settled RMSE + weight × mean torque variation over ``rows``; feasibility and its violation
    (> 0 infeasible: failed runs count 1 each, plus the seconds at the bound beyond the limit)."""
    failed = sum(bool(r["failed"]) for r in rows)
    over = sum(max(0.0, r["saturated_s"] - SATURATION_LIMIT_S) for r in rows if math.isfinite(r["saturated_s"]))
    sat_bad = sum(r["saturated_s"] > SATURATION_LIMIT_S for r in rows)
    fin = [r for r in rows if not r["failed"]]
    if fin:
        rmse = float(np.mean([r["settled_rmse"] for r in fin]))
        tv = float(np.mean([r["torque_variation"] for r in fin]))
        value = rmse + weight * tv
    else:
        rmse = tv = value = float("inf")
    feasible = failed == 0 and sat_bad == 0
    violation = float(failed + over) if not feasible else -1.0
    if not feasible and violation <= 0.0:
        violation = 1e-6
    return {"value": value, "settled_rmse": rmse, "torque_variation": tv, "feasible": feasible,
            "violation": violation, "failed_runs": failed, "saturated_runs": int(sat_bad)}
