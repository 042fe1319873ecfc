"""``adbsmc tune``: a gain search (Optuna TPE) per controller on training seeds, judged on held-out seeds.

The search space of a controller is :data:`TUNED` (its gains; structural settings stay as configured);
each knob's range comes from its :class:`~adbsmc_ros.core.params.Param` bounds intersected with
``initial × [1/SPAN, SPAN]`` (log scale: every tuned knob is a positive gain); a vector gain gets one
scale factor (its per-joint shape kept). The objective of a trial is a campaign on the training seeds
(the campaign's plant error per seed): mean settled RMSE + ``weight`` × mean torque variation; a trial
with any FCI error, a diverged run or |τ| at the bound for longer than :data:`SATURATION_LIMIT_S` is
infeasible (an Optuna constraint; never the best). Trials are asked in batches of a fixed size
(independent of the worker count), every sampler seeded by (seed, trial number), told in trial order:
the same seed gives the same trials with 1, 2 or a Dask cluster of workers, and a resumed study file
(sqlite) continues where it stopped. The best gains are written as a config file the nodes and the
offline runners load as they are, then judged against the initial gains on held-out seeds (the
campaign's intervals and paired comparisons). Several controllers in one call: the fair race (same
budget, same training set, same held-out set). See docs/tuning.md.

Here: the knobs, the search, the config file, the held-out evaluation and the command; what a tune is
asked to do (:class:`TuneSpec`) is :mod:`~adbsmc_ros.studies.tune_spec`, one run and the objective
:mod:`~adbsmc_ros.studies.tune_runs`, the judgement's tables and the history plot
:mod:`~adbsmc_ros.studies.tune_report`; the runs go through :mod:`~adbsmc_ros.studies.executor`.
"""
from __future__ import annotations

import copy
import json
import math
import os
import time
from dataclasses import dataclass

import numpy as np
import yaml

from adbsmc_ros.core.controllers import LABELS, controller_schema
from adbsmc_ros.core.params import ParameterError, config_path

from adbsmc_ros.studies import campaign
from adbsmc_ros.studies.executor import Executor, progress_bar
from adbsmc_ros.studies.tune_report import judge_doc, judge_table, plot_history
from adbsmc_ros.studies.tune_spec import BATCH, STARTUP, TEST_SEED0, TORQUE_WEIGHT, TuneSpec, controllers_named
from adbsmc_ros.studies.tune_runs import SATURATION_LIMIT_S, TWOLINK_TAU_BOUND, TuneJob, objective_of, run_tune_job
from adbsmc_ros.report import outputs

__all__ = ["TUNED", "SPAN", "SATURATION_LIMIT_S", "TWOLINK_TAU_BOUND", "TORQUE_WEIGHT", "BATCH", "STARTUP", "TEST_SEED0",
           "Knob", "knobs_for", "TuneJob", "TuneSpec", "run_tune_job", "objective_of", "tune", "controllers_named",
           "search", "best_trial", "write_config", "rebuild_race", "command"]

PLANTS = ("panda", "fr3", "twolink")

#: The gains searched per controller (dotted under the controller's name, except ``observer_bandwidth``,
#: a setup key). Not searched (structure, not gains): exponents (γ1, γ2, a, μ), the GL memory and sample
#: period, the fuzzy sets' centres and widths, initial adaptive gains, dead zone, leakage σ, switches.
TUNED = {
    "adbsmc": ("alpha", "beta", "c", "k", "delta", "epsilon", "X_inv"),
    "smc": ("lam", "c", "K", "phi"),
    "aismc": ("K_D", "K_P", "c", "phi", "gamma", "K_max"),
    "t2f_sfosmc": ("lambda1", "lambda2", "k_s", "phi", "K_levels"),
    "impedance": ("K", "D"),
    "impedance_ed": ("K", "D"),
    "ctpd": ("Kp", "Kd"),
}
SPAN = 10.0                 # search range: initial × [1/SPAN, SPAN] (log), cut to the Param's bounds


@dataclass(frozen=True)
class Knob:
    """One searched quantity: ``key`` (flat config name), the initial value (a scalar, or the vector the
    scale multiplies), and the range of the suggested number (the value, or the vector's scale)."""

    key: str
    initial: float | tuple
    lo: float
    hi: float
    log: bool = True

    @property
    def vector(self) -> bool:
        return isinstance(self.initial, tuple)

    @property
    def name(self) -> str:
        """The Optuna parameter name: the key, ``.scale`` appended for a vector's scale factor."""
        return self.key + (".scale" if self.vector else "")

    def value(self, x: float):
        return [float(x) * v for v in self.initial] if self.vector else float(x)

    @property
    def start(self) -> float:
        return 1.0 if self.vector else float(self.initial)


def _range(param, initial) -> tuple[float, float]:
    """initial × [1/SPAN, SPAN] ∩ the Param's bounds, for a scalar value or a vector's scale factor."""
    vals = np.atleast_1d(np.asarray(initial, float))
    pos = vals[vals != 0.0]
    if pos.size == 0 or np.any(pos < 0.0):
        raise ParameterError(f"parameter '{param.name}' = {list(vals)}: a searched gain must be positive "
                             f"(its range is a factor {SPAN:g} either side of it)")
    scalar = not isinstance(initial, (list, tuple, np.ndarray))
    ref = float(pos[0]) if scalar else 1.0
    lo, hi = ref / SPAN, ref * SPAN
    shrink = 1e-9  # an open bound is kept out of the range by a relative hair
    if param.lo is not None and param.lo > 0.0:
        lo = max(lo, (param.lo * (1 + shrink if param.lo_open else 1)) / (1.0 if scalar else pos.min()))
    if param.hi is not None:
        hi = min(hi, (param.hi * (1 - shrink if param.hi_open else 1)) / (1.0 if scalar else pos.max()))
    if not lo < hi:
        raise ParameterError(f"parameter '{param.name}': empty search range [{lo}, {hi}]")
    return float(lo), float(hi)


def knobs_for(controller: str, plant: str, config: str | None = None) -> tuple[list[Knob], dict]:
    """(knobs, fixed overrides) of ``controller`` on ``plant`` with the config's gains as the initial point.
    ADBSMC's observer gain: where the config's rule computes X_inv (Panda/FR3 bandwidth rule), the rule's
    ``observer_bandwidth`` is searched; where another rule replaces X_inv (lmi, or the 2-DOF's bandwidth),
    X_inv is searched and the tuned config switches the rule off (X_inv as written)."""
    if controller not in TUNED:
        raise ParameterError(f"unknown controller {controller!r}; allowed: {', '.join(TUNED)}")
    schema = controller_schema(controller)
    fixed: dict = {}
    if plant == "twolink":
        from adbsmc_ros.offline.two_dof import load_paper_config

        exp, gains = load_paper_config(config)
        n = 2
        rule_bw = None
        if controller == "adbsmc" and exp.observer_gain != "table1":
            fixed["observer_gain"] = "table1"  # the 2-DOF's "X_inv as written"
    else:
        from adbsmc_ros.core.config import load_panda_setup

        setup = load_panda_setup(config or plant)
        gains, n = setup.gains, 7
        p = setup.params
        rule_bw = p.observer_bandwidth if (p.observer_gain == "bandwidth" and p.observer_bandwidth > 0) else None
        if controller == "adbsmc" and rule_bw is None and p.observer_gain != "bandwidth":
            fixed.update({"observer_gain": "bandwidth", "observer_bandwidth": 0.0})
    if controller in ("impedance", "impedance_ed") and plant == "twolink" and not gains.get(controller):
        raise ParameterError(f"{controller} has Panda gains only (7 joints); give 2-DOF gains in the config to tune it "
                             "on the 2-DOF plant")
    resolved = schema.resolve(gains.get(controller, {}), n_joints=n, prefix=controller + ".")
    knobs = []
    for name in TUNED[controller]:
        if controller == "adbsmc" and name == "X_inv" and rule_bw is not None:
            from adbsmc_ros.core.config import PANDA_SCHEMA

            lo, hi = _range(PANDA_SCHEMA["observer_bandwidth"], float(rule_bw))
            knobs.append(Knob("observer_bandwidth", float(rule_bw), lo, hi))
            continue
        param = schema[name]
        v = resolved[name]
        initial = tuple(float(x) for x in v) if isinstance(v, np.ndarray) else float(v)
        lo, hi = _range(param, list(initial) if isinstance(initial, tuple) else initial)
        knobs.append(Knob(f"{controller}.{name}", initial, lo, hi))
    return knobs, fixed


def overrides_of(knobs, values: dict, fixed: dict) -> dict:
    """Flat config overrides for the suggested ``values`` ({knob name: number})."""
    out = dict(fixed)
    for k in knobs:
        out[k.key] = k.value(values[k.name])
    return out


# -- the search ------------------------------------------------------------------------------------

def _sampler(seed: int, number: int, n_startup: int):
    import optuna

    # a sampler per trial, seeded by (seed, trial number): the suggestion of trial i depends only on the
    # seed, i and the trials before it, so a resumed study continues exactly as an uninterrupted one
    return optuna.samplers.TPESampler(seed=int(np.random.SeedSequence([int(seed), int(number)]).generate_state(1)[0]),
                                      n_startup_trials=n_startup, multivariate=True, constant_liar=True)


def _study(path, name, settings, seed, n_startup):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = f"sqlite:///{os.path.abspath(path)}"
    study = optuna.create_study(study_name=name, storage=storage, direction="minimize", load_if_exists=True,
                                sampler=_sampler(seed, 0, n_startup))
    stored = study.user_attrs.get("settings")
    if stored is None:
        study.set_user_attr("settings", settings)
    elif stored != json.loads(json.dumps(settings)):
        diff = sorted(k for k in set(stored) | set(settings) if stored.get(k) != json.loads(json.dumps(settings)).get(k))
        raise ParameterError(f"study file {path} holds a search with other settings ({', '.join(diff)}); "
                             f"use another --out, or the same settings to resume")
    return study


def _evaluate_batch(runner, numbers, params_of, knobs, fixed, spec, bar):
    """Run every training job of the trials ``numbers``; return {number: (objective dict, rows)}."""
    jobs, owner = [], []
    for num in numbers:
        ov = tuple(sorted(overrides_of(knobs, params_of[num], fixed).items()))
        for sc in spec["scenarios"]:
            for s in spec["train_seeds"]:
                jobs.append(TuneJob(plant=spec["plant"], config=spec["config"], controller=spec["controller"],
                                    overrides=ov, scenario=sc, seed=s, duration=spec["duration"],
                                    settle_from=spec["settle_from"]))
                owner.append(num)
    rows = runner.map(jobs, bar)
    out = {}
    for num in numbers:
        rs = [r for r, o in zip(rows, owner) if o == num]
        out[num] = (objective_of(rs, spec["weight"]), rs)
    return out


def search(spec: dict, trials: int, runner, out: str, seed: int = 0, batch: int = BATCH, startup: int = 8,
           log=print, progress=True) -> "optuna.Study":  # noqa: F821
    """Run (or resume) the search of ``spec`` until the study holds ``trials`` finished trials."""
    import optuna
    from optuna.trial import TrialState

    knobs, fixed = spec["knobs"], spec["fixed"]
    n_startup = int(startup)
    settings = {k: spec[k] for k in ("plant", "controller", "scenarios", "train_seeds", "duration", "settle_from",
                                     "weight")} | {"config": spec["config_name"], "seed": int(seed), "batch": int(batch),
                                                   "n_startup": n_startup,
                                                   "knobs": [[k.name, k.lo, k.hi] for k in knobs]}
    study = _study(os.path.join(out, "study.db"), f"tune-{spec['controller']}-{spec['plant']}", settings, seed,
                   n_startup)
    runs_path = os.path.join(out, "search_runs.jsonl")
    if not study.trials:  # trial 0 is the initial (untuned) point
        study.enqueue_trial({k.name: k.start for k in knobs})
    done = sum(t.state == TrialState.COMPLETE for t in study.trials)
    if done:
        log(f"  resuming {os.path.join(out, 'study.db')}: {done} of {trials} trials done")
    bar = progress_bar(max(0, trials - done) * len(spec["scenarios"]) * len(spec["train_seeds"]), progress)
    try:
        while True:
            all_t = study.get_trials(deepcopy=False)
            asked = [t for t in all_t if t.state != TrialState.WAITING]  # WAITING: enqueued, not yet asked
            untold = [t for t in asked if t.state == TrialState.RUNNING]  # an interrupted batch's
            if len(asked) - len(untold) >= trials:
                break
            # batch k holds the trial numbers k·batch … (k+1)·batch − 1: finish asking it, then run it
            k = (min(t.number for t in untold) if untold else len(asked)) // batch
            end = min(trials, (k + 1) * batch)
            pending = {t.number: t for t in untold}
            n_asked = len(asked)
            while n_asked < end:
                study.sampler = _sampler(seed, n_asked, n_startup)
                t = study.ask({k_.name: optuna.distributions.FloatDistribution(k_.lo, k_.hi, log=k_.log)
                               for k_ in knobs})
                pending[t.number] = t
                n_asked += 1
            numbers = sorted(pending)
            frozen = {t.number: t for t in study.get_trials(deepcopy=False) if t.number in pending}
            params_of = {num: frozen[num].params for num in numbers}
            results = _evaluate_batch(runner, numbers, params_of, knobs, fixed, spec, bar)
            with outputs.writing(runs_path, f"{os.path.basename(runs_path)} up to its last complete line",
                                 keep_on_error=True), open(runs_path, "a", encoding="utf-8") as fh:
                for num in numbers:
                    for r in results[num][1]:
                        fh.write(json.dumps({"trial": num, **{k: r[k] for k in ("scenario", "seed", "settled_rmse",
                                                                              "torque_variation", "failed",
                                                                              "saturated_s")}}, default=float) + "\n")
            for num in numbers:  # told in trial order
                obj, _ = results[num]
                trial = optuna.trial.Trial(study, frozen[num]._trial_id)
                for key in ("feasible", "violation", "settled_rmse", "torque_variation", "failed_runs",
                            "saturated_runs"):
                    trial.set_user_attr(key, obj[key])
                trial.set_constraint("violation", obj["violation"])  # > 0: infeasible (TPE models it apart)
                study.tell(trial, obj["value"] if math.isfinite(obj["value"]) else float("inf"))
            best = best_trial(study)
            if best is not None:
                bar.set_postfix_str(f"best {best.value:.3e} (trial {best.number})")
    finally:
        bar.close()
    return study


def best_trial(study):
    """The feasible finished trial with the lowest objective (ties: the earlier); None if none is feasible."""
    from optuna.trial import TrialState

    ok = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE and t.user_attrs.get("feasible")
          and t.value is not None and math.isfinite(t.value)]
    return min(ok, key=lambda t: (t.value, t.number)) if ok else None


# -- the config file -------------------------------------------------------------------------------

def write_config(path: str, plant: str, base: str | None, overrides: dict, header: str = "") -> str:
    """The base config (``config/panda.yaml``, ``fr3.yaml`` or ``paper_2dof.yaml`` unless given) with the
    flat ``overrides`` set in its ``/**`` section; checked by loading it back with the same loader."""
    base_path = config_path(base or ("paper_2dof" if plant == "twolink" else plant))
    with open(base_path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh) or {}
    doc = copy.deepcopy(doc)
    section = doc.setdefault("/**", {}).setdefault("ros__parameters", {})
    for key, value in overrides.items():
        parts = key.split(".")
        node = section
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
        for name, other in doc.items():  # a node's own section would win over /**: drop the key there
            if name != "/**":
                n2 = (other or {}).get("ros__parameters") or {}
                for p in parts[:-1]:
                    n2 = n2.get(p, {}) if isinstance(n2, dict) else {}
                if isinstance(n2, dict):
                    n2.pop(parts[-1], None)
    outputs.write_text(path, header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, allow_unicode=True,
                                                     width=120))
    _check_config(path, plant, overrides)
    return path


def _check_config(path, plant, overrides):
    if plant == "twolink":
        from adbsmc_ros.offline.two_dof import load_paper_config

        exp, gains = load_paper_config(path)
        got = {k: (getattr(exp, k) if "." not in k else gains[k.split(".")[0]][k.split(".", 1)[1]]) for k in overrides}
    else:
        from adbsmc_ros.core.config import load_panda_setup

        setup = load_panda_setup(path)
        got = {k: (setup.params[k] if "." not in k else setup.gains[k.split(".")[0]][k.split(".", 1)[1]])
               for k in overrides}
    for k, v in overrides.items():
        a, b = np.asarray(got[k]), np.asarray(v)
        if a.shape != b.shape or (a.dtype.kind in "fi" and not np.array_equal(a.astype(float), b.astype(float))) or \
                (a.dtype.kind not in "fi" and not np.array_equal(a, b)):
            raise RuntimeError(f"{path}: {k} loads as {got[k]!r}, written {v!r}")


# -- judging on held-out seeds -----------------------------------------------------------------------

def evaluate(runner, plant, config, entries, scenarios, seeds, duration, settle_from, bar=None) -> list[dict]:
    """Rows for each ``(label, controller, overrides)`` of ``entries`` × scenarios × seeds."""
    jobs, labels = [], []
    for label, ctrl, ov in entries:
        for sc in scenarios:
            for s in seeds:
                jobs.append(TuneJob(plant=plant, config=config, controller=ctrl, overrides=tuple(sorted(ov.items())),
                                    scenario=sc, seed=s, duration=duration, settle_from=settle_from))
                labels.append(label)
    rows = runner.map(jobs, bar)
    for r, lab in zip(rows, labels):
        r["controller"] = lab
    return rows


# -- the command -----------------------------------------------------------------------------------

def _spec(plant, controller, scenarios, train_seeds, duration, settle_from, weight, config):
    knobs, fixed = knobs_for(controller, plant, config)
    cfg = os.path.abspath(config_path(config)) if config else None
    return {"plant": plant, "controller": controller, "scenarios": list(scenarios), "train_seeds": list(train_seeds),
            "duration": float(duration), "settle_from": float(settle_from), "weight": float(weight), "config": cfg,
            "config_name": config or "", "knobs": knobs, "fixed": fixed}


def _check_args(plant, controllers, scenarios, train, test, trials, duration, settle_from, weight, batch, workers,
                startup):
    if plant not in PLANTS:
        raise ParameterError(f"unknown plant {plant!r}; allowed: {', '.join(PLANTS)}")
    for c in controllers:
        if c not in TUNED:
            raise ParameterError(f"unknown controller {c!r}; allowed: {', '.join(TUNED)}")
    campaign.check_scenarios(plant, scenarios)
    if int(train) < 1:
        raise ParameterError(f"--train-seeds must be >= 1, got {train}")
    if int(test) < 2:
        raise ParameterError(f"--test-seeds must be >= 2 (a confidence interval needs two samples), got {test}")
    if int(trials) < 2:
        raise ParameterError(f"--trials must be >= 2 (the initial gains and one search trial), got {trials}")
    if not (math.isfinite(duration) and duration > settle_from >= 0.0):
        raise ParameterError(f"--duration {duration} s must be longer than --settle-from {settle_from} s (>= 0)")
    if not (math.isfinite(weight) and weight >= 0.0):
        raise ParameterError(f"--torque-weight must be finite and >= 0, got {weight}")
    if int(batch) < 1 or int(workers) < 1 or int(startup) < 1:
        raise ParameterError(f"--batch, --workers and --startup must be >= 1, got {batch}, {workers}, {startup}")


def tune(spec: TuneSpec, log=print) -> dict:
    """Tune each of ``spec.controllers`` (same budget, same training set), write DIR/<name>/{study.db,
    tuned.yaml, heldout.md, heldout.json, history.png, trials.json}; with several controllers also the
    race (DIR/race.md, DIR/race_campaign.json). Returns {controller: result dict, 'race': doc}."""
    if not isinstance(spec, TuneSpec):
        raise TypeError(f"tune() takes a TuneSpec, got {type(spec).__name__}")
    plant, controllers, out = spec.plant, list(spec.controllers), spec.out
    d = campaign.DEFAULTS["twolink" if plant == "twolink" else "panda"]
    scenarios = list(spec.scenarios or d["scenarios"])
    test_scenarios = list(spec.test_scenarios or scenarios)
    T = float(spec.duration if spec.duration is not None else d["duration"])
    settle = float(spec.settle_from if spec.settle_from is not None else d["settle_from"])
    _check_args(plant, controllers, list(dict.fromkeys(scenarios + test_scenarios)), spec.train_seeds, spec.test_seeds,
                spec.trials, T, settle, spec.weight, spec.batch, spec.workers, spec.startup)
    train = list(range(int(spec.train_seed0), int(spec.train_seed0) + int(spec.train_seeds)))
    test = list(range(int(spec.test_seed0), int(spec.test_seed0) + int(spec.test_seeds)))
    if set(train) & set(test):
        raise ParameterError(f"training seeds {train[0]}..{train[-1]} and held-out seeds {test[0]}..{test[-1]} overlap")
    specs = {c: _spec(plant, c, scenarios, train, T, settle, spec.weight, spec.config) for c in controllers}  # validate
    where = f"Dask scheduler {spec.scheduler}" if spec.scheduler is not None else f"{spec.workers} local process(es)"
    log(f"adbsmc tune: {plant}, {', '.join(controllers)}; {spec.trials} trials each (batches of {spec.batch}) × "
        f"{len(scenarios)} scenario(s) × {len(train)} training seeds × {T:g} s; held-out seeds {test[0]}..{test[-1]} × "
        f"{', '.join(test_scenarios)}; "
        f"on {where}")
    outputs.makedirs(out)
    runner = Executor(run_tune_job, spec.workers, spec.scheduler)
    results = {}
    t0 = time.perf_counter()
    try:
        for c in controllers:
            sub = os.path.join(out, c) if len(controllers) > 1 else out
            outputs.makedirs(sub)
            cspec = specs[c]
            log(f"[{c}] search: " + ", ".join(f"{k.name} in [{k.lo:.3g}, {k.hi:.3g}]" for k in cspec["knobs"]))
            tc = time.perf_counter()
            db = os.path.join(sub, "study.db")
            try:
                study = search(cspec, spec.trials, runner, sub, seed=spec.seed, batch=spec.batch, startup=spec.startup,
                               log=log, progress=spec.progress)
            except outputs.OutputError:
                raise
            except Exception as exc:  # the study's SQLite file could not be written (optuna wraps the error)
                why = outputs.reason_of(exc)
                if why is None:
                    raise
                raise outputs.OutputError(db, why) from None
            outputs.kept(db, f"{os.path.relpath(db)} with every trial told (the same command resumes it)")
            results[c] = (_finish(study, cspec, runner, sub, test, test_scenarios, spec.progress, log)
                          | {"search_wall_s": time.perf_counter() - tc})
        if len(controllers) > 1:
            results["race"] = _race(results, plant, controllers, scenarios, test_scenarios, test, T, settle, out,
                                    spec.trials, train, spec.weight, log)
    finally:
        runner.close()
    log(f"adbsmc tune: done in {time.perf_counter() - t0:.0f} s wall; wrote {out}/")
    return results


def _finish(study, spec, runner, sub, test, test_scenarios, progress, log) -> dict:
    from optuna.trial import TrialState

    c, plant, knobs = spec["controller"], spec["plant"], spec["knobs"]
    done = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    initial = next(t for t in done if t.number == 0)
    best = best_trial(study)
    trials_doc = [{"number": t.number, "params": t.params, "value": t.value, **t.user_attrs} for t in done]
    outputs.write_json(os.path.join(sub, "trials.json"), trials_doc, indent=1, default=float)
    imp = plot_history(study, knobs, os.path.join(sub, "history.png"),
                       f"{LABELS.get(c, c)} on {plant}: {len(done)} trials")
    n_inf = sum(not t.user_attrs.get("feasible") for t in done)
    if best is None:
        log(f"[{c}] no feasible trial: nothing written (infeasible: {n_inf})")
        return {"best": None, "initial_value": initial.value, "infeasible": n_inf, "importances": imp}
    best_ov = overrides_of(knobs, best.params, spec["fixed"])
    header = (f"# adbsmc tune: {LABELS.get(c, c)} on {plant}, best of {len(done)} trials (trial {best.number}; "
              f"objective {best.value:.4e} vs {initial.value:.4e} for the initial gains)\n"
              f"# on training seeds {spec['train_seeds'][0]}..{spec['train_seeds'][-1]}, scenarios "
              f"{', '.join(spec['scenarios'])}, {spec['duration']:g} s. Base: "
              f"{spec['config_name'] or ('paper_2dof' if plant == 'twolink' else plant)}.yaml; only "
              f"{', '.join(best_ov)} changed.\n")
    write_config(os.path.join(sub, "tuned.yaml"), plant, spec["config"], best_ov, header)
    init_ov = overrides_of(knobs, initial.params, spec["fixed"])
    bar = progress_bar(2 * len(test_scenarios) * len(test), progress)
    try:
        rows = evaluate(runner, plant, spec["config"], [(c + "@initial", c, init_ov), (c + "@tuned", c, best_ov)],
                        test_scenarios, test, spec["duration"], spec["settle_from"], bar)
    finally:
        bar.close()
    meta = {"plant": plant, "controller": c, "reference": c + "@initial", "seeds": len(test), "seed0": test[0],
            "scenarios": test_scenarios, "train_scenarios": spec["scenarios"], "duration": spec["duration"], "settle_from": spec["settle_from"],
            "train_seeds": spec["train_seeds"], "trials": len(done), "best_trial": best.number,
            "objective_best": best.value, "objective_initial": initial.value, "infeasible_trials": n_inf,
            "weight": spec["weight"], "tuned": {k: (v if not isinstance(v, np.ndarray) else v.tolist())
                                               for k, v in best_ov.items()}, "importances": imp}
    doc = judge_doc(rows, [c + "@initial", c + "@tuned"], test_scenarios, c + "@initial", meta)
    text = (f"# adbsmc tune: {LABELS.get(c, c)} on {plant}\n\n"
            f"Training objective (mean settled RMSE + {spec['weight']:g} × mean torque variation, seeds "
            f"{spec['train_seeds'][0]}..{spec['train_seeds'][-1]}): initial {initial.value:.4e}, tuned {best.value:.4e} "
            f"(trial {best.number} of {len(done)}; {n_inf} infeasible).\n\nTuned: "
            + ", ".join(f"`{k}` = {np.round(np.asarray(v, float), 4).tolist() if isinstance(v, list) else v}"
                        for k, v in best_ov.items()) + "\n\n"
            + judge_table(doc, f"Held-out seeds {test[0]}..{test[-1]} ({len(test)}) × {', '.join(test_scenarios)}, "
                               "initial vs tuned"))
    outputs.write_json(os.path.join(sub, "heldout.json"), doc | {"rows": rows}, indent=1, default=float)
    outputs.write_text(os.path.join(sub, "heldout.md"), text)
    log(text)
    return {"best": best.number, "objective_best": best.value, "objective_initial": initial.value,
            "overrides": best_ov, "initial_overrides": init_ov, "infeasible": n_inf, "importances": imp,
            "heldout": doc, "rows": rows, "config": os.path.join(sub, "tuned.yaml")}


def _race(results, plant, controllers, scenarios, test_scenarios, test, T, settle, out, trials, train, weight,
          log) -> dict:
    """The fair race: every tuned controller on the same held-out rows (re-used from each one's judgement),
    paired against ADBSMC tuned (or the first); written as a campaign document (tools/paper_claims.py)."""
    rows = []
    for c in controllers:
        r = results[c]
        if r.get("best") is None:
            continue
        rows += [dict(x, controller=c) for x in r["rows"] if x["controller"] == c + "@tuned"]
    names = [c for c in controllers if results[c].get("best") is not None]
    ref = "adbsmc" if "adbsmc" in names else names[0]
    meta = {"plant": "twolink" if plant == "twolink" else "panda", "robot": plant, "controllers": names,
            "scenarios": list(test_scenarios), "train_scenarios": list(scenarios), "seeds": len(test), "seed0": test[0],
            "duration": T, "settle_from": settle,
            "reference": ref, "tuned": True, "trials": trials, "train_seeds": train, "weight": weight,
            "labels": {c: LABELS[c] for c in names}}
    doc = judge_doc(rows, names, test_scenarios, ref, meta)
    outputs.write_json(os.path.join(out, "race_campaign.json"), doc, indent=1, default=float)
    # the initial gains on the same held-out seeds (no new runs): today's verdicts on the race's seeds
    rows0 = [dict(x, controller=c) for c in names for x in results[c]["rows"] if x["controller"] == c + "@initial"]
    doc0 = judge_doc(rows0, names, test_scenarios, ref, meta | {"tuned": False})
    outputs.write_json(os.path.join(out, "race_initial_campaign.json"), doc0, indent=1, default=float)
    lines = [f"# The fair race on {plant}: {len(names)} controllers, each tuned with {trials} trials", "",
             f"Same training set (seeds {train[0]}..{train[-1]} × {', '.join(scenarios)}, {T:g} s), same objective "
             f"(settled RMSE + {weight:g} × torque variation), same held-out seeds {test[0]}..{test[-1]} × "
             f"{', '.join(test_scenarios)}.", "",
             "| controller | training objective: initial → tuned | infeasible trials | tuned |", "|---|---|---:|---|"]
    for c in controllers:
        r = results[c]
        tuned = ", ".join(f"{k.split('.', 1)[-1]} = {np.round(np.asarray(v, float), 3).tolist()}"
                          for k, v in (r.get("overrides") or {}).items())
        lines.append(f"| {LABELS.get(c, c)} | {r['objective_initial']:.3e} → "
                     f"{r.get('objective_best', float('nan')):.3e} | {r['infeasible']} | {tuned} |")
    lines += ["", "## Held-out: each controller's initial → tuned gains (paired by seed; mean [95 % CI])", "",
              "| controller | scenario | settled RMSE initial | settled RMSE tuned | tuned / initial | verdict | "
              "torque variation initial → tuned |", "|---|---|---|---|---:|---|---|"]
    for c in names:
        h = results[c]["heldout"]
        summ = {(e["controller"], e["scenario"]): e for e in h["summary"]}
        for sc in test_scenarios:
            p = next(x for x in h["paired"] if x["scenario"] == sc and x["metric"] == "settled_rmse")
            i0, i1 = summ[(c + "@initial", sc)], summ[(c + "@tuned", sc)]
            verdict = {"other better": "tuned better", "reference better": "initial better"}.get(p["verdict"], p["verdict"])
            lines.append(f"| {LABELS.get(c, c)} | {sc} | {campaign.fmt_ci(i0['settled_rmse'])} | "
                         f"{campaign.fmt_ci(i1['settled_rmse'])} | {p['ratio_of_means']:.2f} | {verdict} | "
                         f"{i0['torque_variation']['mean']:.3g} → {i1['torque_variation']['mean']:.3g} |")
    lines.append("")
    lines.append(judge_table(doc, "Held-out, every controller tuned"))
    lines.append(judge_table(doc0, "Held-out, every controller at its initial gains (the same seeds)"))
    text = "\n".join(lines)
    outputs.write_text(os.path.join(out, "race.md"), text)
    log(text)
    return doc


def rebuild_race(out: str, log=print) -> dict:
    """Rewrite DIR/race.md and the race documents from each controller's DIR/<c>/heldout.json (no runs)."""
    results, meta = {}, None
    for c in TUNED:
        path = os.path.join(out, c, "heldout.json")
        if not os.path.exists(path):
            continue
        with open(path, encoding="utf-8") as fh:
            h = json.load(fh)
        m = h["meta"]
        meta = meta or m
        results[c] = {"best": m["best_trial"], "objective_best": m["objective_best"],
                      "objective_initial": m["objective_initial"], "infeasible": m["infeasible_trials"],
                      "overrides": m["tuned"], "rows": h["rows"], "heldout": h}
    if not results:
        raise ParameterError(f"no DIR/<controller>/heldout.json under {out}")
    test = list(range(meta["seed0"], meta["seed0"] + meta["seeds"]))
    return _race(results, meta["plant"], list(results), meta.get("train_scenarios", meta["scenarios"]),
                 meta["scenarios"], test, meta["duration"], meta["settle_from"], out, meta["trials"],
                 meta["train_seeds"], meta["weight"], log)


def command(spec: TuneSpec) -> int:
    """The command's work: :func:`tune` on the spec its arguments built (:func:`adbsmc_ros.commands.tune.spec_of`)."""
    tune(spec)
    return 0
