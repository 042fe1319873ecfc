"""``adbsmc tune`` on the 2-DOF: a short search improves the training objective over the initial gains
(recomputed here from the written config through the offline runner, not read back from the study),
writes a config that the loaders take; the same seed gives the same trials with 1 worker, 2 worker
processes and a Dask cluster, and after an interrupted batch; held-out seeds never reach the search;
infeasible trials are never the best; search ranges follow the Param bounds."""
import json
import math

import numpy as np
import pytest

from adbsmc_ros.core.params import Param, ParameterError
from adbsmc_ros.studies import tune as tune_mod
from helpers.paths import REPO

# One short search: computed-torque PD, Case Two (its 15 N·m step at 1.3 s inside the 1.6 s run), 2 training
# seeds, 8 trials in batches of 3 (the last batch partial), TPE after 2 random trials, 2 held-out seeds. The
# initial gains are config/paper_2dof.yaml's with a soft CT-PD (ω_n = 5 rad/s, ζ = 1: Kp 25, Kd 10) — the
# printed w(q) leaves it a steady error of ~g/Kp, so stiffer gains within the torque bound are better.
CTRL = "ctpd"
SMALL = dict(plant="twolink", controllers=(CTRL,), scenarios=("case_two",), train_seeds=2, test_seeds=2, trials=8,
             batch=3, startup=2, duration=1.6, settle_from=1.0, progress=False)
TRAIN, TEST = [0, 1], [tune_mod.TEST_SEED0, tune_mod.TEST_SEED0 + 1]


def _tune(**spec):
    """``tune()`` on the TuneSpec of these fields, quietly."""
    return tune_mod.tune(tune_mod.TuneSpec(**spec), log=lambda *a, **k: None)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    import yaml

    from adbsmc_ros.core.params import config_path

    doc = yaml.safe_load(open(config_path("paper_2dof"), encoding="utf-8"))
    doc["/**"]["ros__parameters"]["ctpd"] = {"Kp": [25.0, 25.0], "Kd": [10.0, 10.0]}
    path = tmp_path_factory.mktemp("base") / "soft_ctpd.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return str(path)


def _trials(out):
    """Every trial's number, params and objective, as JSON text (exact floats)."""
    doc = json.loads((out / "trials.json").read_text())
    return json.dumps([[t["number"], t["params"], t["value"], t["feasible"]] for t in doc])


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory, base):
    out = tmp_path_factory.mktemp("tune2")
    res = _tune(**SMALL, config=base, workers=2, out=str(out))
    return out, res[CTRL]


def _objective_from_config(path, seeds):
    """The training objective by hand: the campaign's plant per seed, run_case, settled RMSE of joints 1–2
    (t ≥ settle_from) and mean |Δτ| per step, averaged over the seeds."""
    from adbsmc_ros.studies.campaign import sample_uncertainty
    from adbsmc_ros.offline.two_dof import load_paper_config, run_case

    exp, gains = load_paper_config(path)
    rmse, tv = [], []
    for s in seeds:
        u = sample_uncertainty("twolink", s)
        e2 = exp.replace(random_seed=s, payload=u["payload"], friction_scale=u["friction_scale"],
                         mass_error=np.asarray(u["mass_error"]), command_delay=u["command_delay"])
        r = run_case(CTRL, "case_two", e2, gains, SMALL["duration"])
        keep = r.t >= SMALL["settle_from"] - 1e-12
        e = (r.q - r.q_d)[keep, :2]
        rmse.append(math.sqrt(float(np.mean(e ** 2))))
        tv.append(float(np.mean(np.abs(np.diff(r.tau[keep, :2], axis=0)))))
    return float(np.mean(rmse)) + tune_mod.TORQUE_WEIGHT * float(np.mean(tv))


@pytest.mark.slow  # a few short searches: ~10-35 s on two busy cores
def test_short_search_improves_the_training_objective_and_writes_a_config_that_loads(two_workers, base):
    from adbsmc_ros.offline.two_dof import load_paper_config

    out, res = two_workers
    cfg = out / "tuned.yaml"
    assert res["best"] != 0 and res["config"] == str(cfg)
    tuned, initial = _objective_from_config(str(cfg), TRAIN), _objective_from_config(base, TRAIN)
    assert tuned < initial  # the search found better gains than the initial ones …
    # … and the file holds exactly the gains the search scored (same runs, same arithmetic order up to
    # the mean: 1e-12 relative)
    assert tuned == pytest.approx(res["objective_best"], rel=1e-12)
    assert initial == pytest.approx(res["objective_initial"], rel=1e-12)
    exp_t, gains_t = load_paper_config(str(cfg))
    exp_0, gains_0 = load_paper_config(base)
    assert exp_t.to_plain() == exp_0.to_plain()
    for name in gains_0:
        if name != CTRL:
            assert gains_t[name] == gains_0[name]
    changed = {k for k in gains_0[CTRL] if gains_t[CTRL][k] != gains_0[CTRL][k]}
    assert changed and changed <= set(tune_mod.TUNED[CTRL])
    # the judgement on held-out seeds is there, initial vs tuned
    doc = json.loads((out / "heldout.json").read_text())
    assert {r["seed"] for r in doc["rows"]} == set(TEST)
    assert {e["controller"] for e in doc["summary"]} == {CTRL + "@initial", CTRL + "@tuned"}
    assert (out / "history.png").stat().st_size > 5000 and "Held-out" in (out / "heldout.md").read_text()


@pytest.mark.slow  # a few short searches: ~10-35 s on two busy cores
def test_one_worker_gives_the_same_trials_and_held_out_seeds_never_enter_the_search(two_workers, base, tmp_path,
                                                                                   monkeypatch):
    seen = {"search": [], "after": []}
    phase = ["search"]
    run = tune_mod.run_tune_job
    search = tune_mod.search

    def recording_job(job):
        seen[phase[0]].append(job.seed)
        return run(job)

    def recording_search(*a, **k):
        phase[0] = "search"
        try:
            return search(*a, **k)
        finally:
            phase[0] = "after"

    monkeypatch.setattr(tune_mod, "run_tune_job", recording_job)
    monkeypatch.setattr(tune_mod, "search", recording_search)
    _tune(**SMALL, config=base, workers=1, out=str(tmp_path))
    assert _trials(tmp_path) == _trials(two_workers[0])
    assert len(seen["search"]) == SMALL["trials"] * len(TRAIN) and set(seen["search"]) == set(TRAIN)
    assert not set(seen["search"]) & set(TEST)
    assert sorted(set(seen["after"])) == TEST  # the held-out seeds: judged, after the search only
    searched = {json.loads(line)["seed"] for line in (tmp_path / "search_runs.jsonl").read_text().splitlines()}
    assert searched == set(TRAIN)


@pytest.mark.slow  # a few short searches: ~10-35 s on two busy cores
def test_a_dask_cluster_gives_the_same_trials(two_workers, base, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        _tune(**SMALL, config=base, workers=1, scheduler=cluster.scheduler_address, out=str(tmp_path))
    assert _trials(tmp_path) == _trials(two_workers[0])


@pytest.mark.slow  # a few short searches: ~10-35 s on two busy cores
def test_an_interrupted_search_resumes_where_it_stopped(two_workers, base, tmp_path, monkeypatch):
    """Killed in the middle of the second batch (the trials asked, not told): the next call runs only what
    is left and ends with the trials of the uninterrupted search."""
    calls = []
    run = tune_mod.run_tune_job

    def dies_on_the_eighth_run(job):
        calls.append(job)
        if len(calls) == 8:  # batch 0 = trials 0, 1, 2 (6 runs); the 2nd run of trial 3
            raise KeyboardInterrupt
        return run(job)

    monkeypatch.setattr(tune_mod, "run_tune_job", dies_on_the_eighth_run)
    with pytest.raises(KeyboardInterrupt):
        _tune(**SMALL, config=base, workers=1, out=str(tmp_path))
    monkeypatch.setattr(tune_mod, "run_tune_job", run)
    counted = []
    monkeypatch.setattr(tune_mod, "run_tune_job", lambda job: counted.append(job) or run(job))
    _tune(**SMALL, config=base, workers=1, out=str(tmp_path))
    assert _trials(tmp_path) == _trials(two_workers[0])
    # resumed: trials 3, 4, 5 (the interrupted batch, re-run whole), 6, 7 → 5 trials' training runs, + held-out
    assert len(counted) == 5 * len(TRAIN) + 2 * len(TEST)
    # a finished study is not run again; other settings on the same study file are refused
    counted.clear()
    _tune(**SMALL, config=base, workers=1, out=str(tmp_path))
    assert len(counted) == 2 * len(TEST)
    with pytest.raises(ParameterError, match="other settings"):
        _tune(**(SMALL | {"train_seeds": 3}), config=base, workers=1, out=str(tmp_path))


def test_infeasible_is_a_constraint_never_the_best():
    import optuna
    from optuna.distributions import FloatDistribution

    ok = {"failed": False, "settled_rmse": 1e-3, "torque_variation": 0.1, "saturated_s": 0.0}
    assert tune_mod.objective_of([ok, ok], 1e-3) == tune_mod.objective_of([ok], 1e-3)
    feas = tune_mod.objective_of([ok], 1e-3)
    assert feas["feasible"] and feas["value"] == pytest.approx(1e-3 + 1e-3 * 0.1) and feas["violation"] <= 0
    sat = tune_mod.objective_of([ok, ok | {"saturated_s": tune_mod.SATURATION_LIMIT_S + 0.05}], 1e-3)
    assert not sat["feasible"] and sat["violation"] == pytest.approx(0.05) and sat["saturated_runs"] == 1
    at_limit = tune_mod.objective_of([ok | {"saturated_s": tune_mod.SATURATION_LIMIT_S}], 1e-3)
    assert at_limit["feasible"]  # "longer than" the limit
    inf = {k: float("inf") for k in ok} | {"failed": True}
    failed = tune_mod.objective_of([ok, inf], 1e-3)
    assert not failed["feasible"] and failed["violation"] >= 1 and failed["value"] == pytest.approx(feas["value"])
    # a study whose lowest value is infeasible: the best is the feasible one
    study = optuna.create_study()
    dist = {"x": FloatDistribution(0.0, 1.0)}
    for x, value, feasible in ((0.1, 0.5, True), (0.2, 0.1, False), (0.3, 0.4, True)):
        t = optuna.trial.create_trial(params={"x": x}, distributions=dist, value=value,
                                      user_attrs={"feasible": feasible})
        study.add_trial(t)
    assert tune_mod.best_trial(study).params["x"] == 0.3


def test_torque_at_the_bound_for_long_is_measured_on_the_run():
    """CT-PD at 8.84 × Kp meets the 1 rad initial error with ~900 N·m: |τ| stays at or above 0.99 × the
    2-DOF bound for longer than the limit; the count is checked against the run's own torques."""
    from adbsmc_ros.studies.campaign import sample_uncertainty
    from adbsmc_ros.offline.two_dof import load_paper_config, run_case

    ov = {"ctpd.Kp": [884.0, 884.0]}
    row = tune_mod.run_tune_job(tune_mod.TuneJob(plant="twolink", config=None, controller="ctpd", overrides=tuple(ov.items()),
                                                 scenario="case_one", seed=0, duration=1.0, settle_from=0.5))
    exp, gains = load_paper_config(None, ov)
    u = sample_uncertainty("twolink", 0)
    r = run_case("ctpd", "case_one", exp.replace(random_seed=0, payload=u["payload"], friction_scale=u["friction_scale"],
                                                 mass_error=np.asarray(u["mass_error"]),
                                                 command_delay=u["command_delay"]), gains, 1.0)
    at = (np.abs(r.tau) >= 0.99 * tune_mod.TWOLINK_TAU_BOUND).any(axis=1)
    assert row["saturated_s"] == pytest.approx(at.sum() * 1e-3)
    assert row["saturated_s"] > tune_mod.SATURATION_LIMIT_S
    assert not tune_mod.objective_of([row], 1e-3)["feasible"]


def test_search_ranges_follow_the_param_bounds():
    # (0, ∞) gains: initial × [1/SPAN, SPAN]; a vector's scale factor keeps every element in its bounds
    assert tune_mod._range(Param("g", float, 2.0, lo=0.0, lo_open=True), 2.0) == pytest.approx((0.2, 20.0))
    lo, hi = tune_mod._range(Param("d", float, 0.5, lo=0.0, hi=1.0, lo_open=True, hi_open=True), 0.5)
    assert lo == pytest.approx(0.05) and 1.0 - 1e-8 < hi < 1.0  # the open bound 1 stays out
    lo, hi = tune_mod._range(Param("v", float, [1.0, 4.0], lo=0.5, hi=10.0, size=2), [1.0, 4.0])
    assert (lo, hi) == pytest.approx((0.5, 2.5))  # 0.5 · 1 ≥ 0.5 and 2.5 · 4 ≤ 10
    with pytest.raises(ParameterError, match="positive"):
        tune_mod._range(Param("z", float, 0.0, lo=0.0), 0.0)
    knobs, fixed = tune_mod.knobs_for("adbsmc", "twolink")
    assert [k.name for k in knobs] == [f"adbsmc.{n}" + (".scale" if n not in ("k", "delta") else "")
                                       for n in tune_mod.TUNED["adbsmc"]] and fixed == {}
    delta = next(k for k in knobs if k.key == "adbsmc.delta")
    assert (delta.lo, delta.hi, delta.log) == pytest.approx((0.001, 0.1, True))
    # on the Panda, the observer rule computes X_inv: its bandwidth is what is searched
    knobs, fixed = tune_mod.knobs_for("adbsmc", "panda")
    bw = next(k for k in knobs if k.key == "observer_bandwidth")
    assert (bw.lo, bw.hi) == pytest.approx((5.0, 500.0)) and not any(k.key == "adbsmc.X_inv" for k in knobs)


def test_a_panda_config_written_by_tune_loads_in_the_setup_and_runs(tmp_path):
    """The file the nodes take (-p config:=…/tuned.yaml): load_panda_setup gives the tuned gains, every
    other value as in config/panda.yaml, and the offline runner runs on it."""
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.offline.panda import run_offline

    knobs, fixed = tune_mod.knobs_for("smc", "panda")
    ov = tune_mod.overrides_of(knobs, {k.name: (0.5 if k.vector else 0.02) for k in knobs}, fixed)
    path = tune_mod.write_config(str(tmp_path / "tuned.yaml"), "panda", None, ov, "# test\n")
    s, s0 = load_panda_setup(path), load_panda_setup()
    assert s.gains["smc"]["K"] == [4.5] * 7 and s.gains["smc"]["phi"] == 0.02
    assert s.gains["adbsmc"] == s0.gains["adbsmc"] and s.params.to_plain() == s0.params.to_plain()
    r = run_offline("smc", "random", duration=0.05, setup=s)
    assert np.all(np.isfinite(r.q)) and not r.info["errors"]


def test_bad_tune_input_is_a_clear_error(capsys):
    from adbsmc_ros.cli import main

    assert main(["tune", "--controller", "nope", "--plant", "twolink"]) == 2
    assert main(["tune", "--controller", "smc", "--test-seeds", "1"]) == 2
    assert main(["tune", "--controller", "smc", "--train-seeds", "5", "--test-seed0", "3"]) == 2
    assert main(["tune", "--controller", "impedance", "--plant", "twolink"]) == 2
    assert main(["tune", "--controller", "smc", "--plant", "panda", "--scenarios", "case_one"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "--test-seeds" in err and "overlap" in err and "Panda gains only" in err
    assert "case_one" in err


def test_paper_claims_prints_the_tuned_verdict_beside_todays(tmp_path, capsys):
    """tools/paper_claims.py A.json --tuned B.json: one row per claim with both verdicts (constructed docs)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("paper_claims", Path(REPO) / "tools" / "paper_claims.py")
    pc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pc)

    def doc(verdict, path):
        pairs = [{"scenario": "case_one", "metric": "whole_rmse", "other": o, "verdict": verdict, "ratio_of_means": 2.0,
                  "win_fraction": 1.0, "diff_other_minus_reference": {"ci95": [1.0, 2.0]}, "test": "t"}
                 for o in ("smc", "t2f_sfosmc", "aismc")]
        path.write_text(json.dumps({"meta": {"plant": "twolink", "seeds": 3, "duration": 8.0}, "paired": pairs}))
        return str(path)

    today, tuned = doc("reference better", tmp_path / "a.json"), doc("other better", tmp_path / "b.json")
    assert pc.main([today, "--tuned", tuned]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| 5.1a"))
    assert row.count("**holds**") == 1 and row.count("**does not hold**") == 1
    assert row.index("**holds**") < row.index("**does not hold**")  # today's first, then the tuned one


def test_the_race_pairs_every_tuned_controller_on_the_same_held_out_runs(tmp_path):
    """Two controllers, the same budget and seeds: the race document holds each one's tuned held-out rows
    (the very rows of its own judgement), paired against the first; the initial gains' document beside it."""
    res = _tune(plant="twolink", controllers=("smc", "ctpd"), scenarios=("case_one",), train_seeds=1, test_seeds=2,
                trials=2, batch=2, startup=1, duration=0.6, settle_from=0.3, workers=1, out=str(tmp_path), progress=False)
    race = json.loads((tmp_path / "race_campaign.json").read_text())
    init = json.loads((tmp_path / "race_initial_campaign.json").read_text())
    assert race["meta"]["reference"] == "smc" and race["meta"]["trials"] == 2
    (pair,) = [p for p in race["paired"] if p["metric"] == "settled_rmse"]
    own = {c: {r["seed"]: r["settled_rmse"] for r in res[c]["rows"] if r["controller"] == c + "@tuned"}
           for c in ("smc", "ctpd")}
    assert set(own["smc"]) == set(own["ctpd"]) == set(TEST)
    diff = np.mean([own["ctpd"][s] - own["smc"][s] for s in TEST])
    assert pair["other"] == "ctpd" and pair["diff_other_minus_reference"]["mean"] == pytest.approx(diff, rel=1e-12)
    assert {e["controller"] for e in init["summary"]} == {"smc", "ctpd"}
    assert (tmp_path / "smc" / "tuned.yaml").exists() and (tmp_path / "ctpd" / "tuned.yaml").exists()
    assert "initial → tuned" in (tmp_path / "race.md").read_text()
    assert tune_mod.rebuild_race(str(tmp_path), log=lambda *a: None)["paired"] == race["paired"]
