"""``adbsmc campaign``: statistics against scipy and the t-table, paired comparisons on constructed data,
the recovery time on a synthetic signal, the uncertainty draws, the plant knobs, determinism, and the
same numbers from the local and the Dask executor on a tiny campaign."""
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats

from adbsmc_ros.studies.campaign import (
    CampaignJob,
    _recovery,
    execute,
    mean_ci,
    paired,
    sample_uncertainty,
    summarize,
)
from helpers.paths import REPO


def test_mean_ci_matches_scipy_and_the_t_table():
    x = np.array([2.1, 2.5, 1.9, 2.8, 2.2])
    s = mean_ci(x)
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert_allclose(s["ci95"], [lo, hi], rtol=1e-12)
    # by hand: t_{0.975, 4} = 2.776 (printed t-table, 3 decimals)
    half = 2.776 * x.std(ddof=1) / np.sqrt(5)
    assert_allclose(s["ci95"], [x.mean() - half, x.mean() + half], rtol=2e-4)
    assert s["std"] == pytest.approx(np.std(x, ddof=1)) and s["n"] == 5 and s["n_failed"] == 0


def test_mean_ci_counts_failed_runs_apart():
    s = mean_ci([1.0, 2.0, np.inf, 3.0])
    assert s["n"] == 3 and s["n_failed"] == 1 and s["mean"] == pytest.approx(2.0)


def _rows(values):
    return [{"controller": c, "scenario": "x", "seed": i, "settled_rmse": v, "failed": False}
            for c, vs in values.items() for i, v in enumerate(vs)]


def test_paired_comparison_on_constructed_data():
    ref = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    worse = [v + 0.5 + 0.01 * i for i, v in enumerate(ref)]          # always 0.5.. higher: reference wins 6/6
    mixed = [1.1, 1.9, 3.1, 3.9, 5.1, 5.9]                           # ±0.1 alternating: mean difference 0
    rows = _rows({"a": ref, "b": worse, "c": mixed})
    res = {p["other"]: p for p in paired(rows, "a", ["a", "b", "c"], ["x"])}
    assert res["b"]["win_fraction"] == 1.0 and res["b"]["verdict"] == "reference better"
    d = np.array(worse) - np.array(ref)
    lo, hi = stats.t.interval(0.95, len(d) - 1, loc=d.mean(), scale=stats.sem(d))
    assert_allclose(res["b"]["diff_other_minus_reference"]["ci95"], [lo, hi], rtol=1e-12)
    assert res["c"]["win_fraction"] == 0.5 and res["c"]["verdict"] == "not distinguishable"
    rows_flip = _rows({"a": worse, "b": ref})
    assert paired(rows_flip, "a", ["a", "b"], ["x"])[0]["verdict"] == "other better"


def test_summary_entry_layout():
    rows = [{"controller": "smc", "scenario": "x", "seed": i, "failed": False, "whole_rmse": 1.0 + i,
             "settled_rmse": 0.1 * (i + 1), "max_abs": 2.0, "settled_max_abs": 1.0, "torque_variation": 0.01,
             "recovery_s": float("nan")} for i in range(3)]
    (e,) = summarize(rows, ["smc"], ["x"])
    assert e["controller"] == "smc" and e["scenario"] == "x" and e["n"] == 3
    for k in ("whole_rmse", "settled_rmse", "max_abs"):
        assert set(e[k]) >= {"mean", "std", "ci95"}
    assert "recovery_s" not in e  # no event in this scenario
    assert e["whole_rmse"]["mean"] == pytest.approx(2.0)


def test_recovery_time_on_a_synthetic_signal():
    """|e| = 1e-3 before the event at 3 s, a bump to 1e-2 decaying as exp(−(t−3)/0.1): it falls below
    1.5e-3 (1.5× the pre-event level) at t − 3 = 0.1 ln(1e-2 / 5e-4) … i.e. where 1e-3 + 1e-2 e^{−τ/0.1} = 1.5e-3."""
    t = np.arange(0, 5, 0.001)
    e = np.full(t.size, 1e-3)
    after = t >= 3.0
    e[after] += 1e-2 * np.exp(-(t[after] - 3.0) / 0.1)
    expected = 0.1 * np.log(1e-2 / 5e-4)
    assert _recovery(t, e[:, None], 3.0) == pytest.approx(expected, abs=2e-3)  # one sample = 1 ms
    assert _recovery(t, np.full((t.size, 1), 1e-3), 3.0) == 0.0
    grows = np.where(after, 1.0, 1e-3)
    assert _recovery(t, grows[:, None], 3.0) == float("inf")


def test_uncertainty_draws_are_deterministic_and_in_range():
    a, b = sample_uncertainty("panda", 3), sample_uncertainty("panda", 3)
    assert a == b and a != sample_uncertainty("panda", 4)
    for s in range(30):
        u = sample_uncertainty("panda", s)
        assert 0 <= u["payload"] <= 3 and 0.5 <= u["friction_scale"] <= 1.5
        assert all(-0.2 <= x <= 0.2 for x in u["link_mass_error"]) and u["command_delay"] in (0, 1)
    assert {sample_uncertainty("twolink", s)["command_delay"] for s in range(30)} == {0, 1}


def test_link_mass_error_scales_the_true_model_only_and_keeps_the_state():
    from adbsmc_ros.offline.panda import apply_link_mass_error
    from sim_bridge.panda_plant import PandaPlant

    import mujoco

    p = PandaPlant({})
    q0 = p.q.copy()
    bid = mujoco.mj_name2id(p.model, mujoco.mjtObj.mjOBJ_BODY, "panda_link3")
    m_before, g_nom = p.model.body_mass[bid], p.gravity()
    apply_link_mass_error(p, [0.1] * 7)
    assert p.model.body_mass[bid] == pytest.approx(1.1 * m_before)
    assert_allclose(p.q, q0)  # mj_setConst moves the state to qpos0; it must be put back
    assert_allclose(p.gravity(), g_nom)  # FCI's gravity model stays nominal
    assert np.abs(p.true_gravity() - g_nom).max() > 0.5  # N·m: the true arm got heavier


def test_command_delay_holds_the_first_command_back():
    """With one cycle of delay the plant's first period runs on τ = 0: the 2-DOF state at step 1 equals
    a free step of the same plant (zero torque, the same held disturbance)."""
    from adbsmc_ros.core.disturbances import PaperW
    from adbsmc_ros.core.models import ScaledModel, TwoLinkModel
    from adbsmc_ros.offline.two_dof import disturbance_for, load_paper_config, run_case
    from sim_bridge.two_link_plant import TwoDofPlant

    exp, gains = load_paper_config()
    exp = exp.replace(command_delay=1, duration=0.01)
    r = run_case("smc", "case_one", exp, gains)
    plant = TwoDofPlant(ScaledModel(TwoLinkModel(), exp.plant_scale), exp.control_dt, exp.n_substeps)
    plant.reset(np.array(exp.q0), np.array(exp.dq0))
    w, held = disturbance_for("case_one", exp, 9.8)
    assert isinstance(w, PaperW)
    plant.step(np.zeros(2) + held(0.0), lambda q, dq: w(0.0, q, dq))
    assert_allclose(r.q[1], plant.q, atol=1e-12)
    assert np.abs(r.tau[0]).max() > 1.0  # the controller did command a torque at step 0


JOBS = [CampaignJob(plant="twolink", controller=c, scenario=sc, seed=s, duration=0.4, settle_from=0.2)
        for c in ("smc", "adbsmc") for sc in ("case_one",) for s in (0, 1)]


def _strip(rows):
    """Everything but the wall time, as JSON text (NaN-safe comparison, full float precision)."""
    return json.dumps([{k: v for k, v in r.items() if k != "wall_s"} for r in rows])


def test_same_seed_same_numbers_in_process_and_on_dask():
    from distributed import Client, LocalCluster

    local = _strip(execute(JOBS, workers=1, progress=False))
    again = _strip(execute(JOBS, workers=1, progress=False))
    assert local == again  # deterministic
    rows = json.loads(local)
    assert rows[0]["uncertainty"] != rows[1]["uncertainty"]  # seeds differ → plants differ
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        # the --scheduler ADDR path: execute() opens (and closes) its own Client on the address
        dask_rows = _strip(execute(JOBS, scheduler=cluster.scheduler_address, progress=False))
        with Client(cluster) as client:  # and a Client handed in
            dask_rows2 = _strip(execute(JOBS[:1], scheduler=client, progress=False))
    assert dask_rows == local
    assert dask_rows2 == _strip(json.loads(local)[:1])


def test_a_panda_worker_keeps_its_plant_across_a_seed(monkeypatch):
    """Two Panda jobs of one seed in one worker: the second resets the first's plant (no rebuild) and gives
    the numbers of a worker that builds it afresh; the next seed (another payload) builds a new one. Jobs
    run seed by seed, results come back in the order of the jobs."""
    from adbsmc_ros.offline import panda as offline_panda

    cache = offline_panda.PlantCache()
    monkeypatch.setattr(offline_panda, "worker_plants", lambda: cache)
    jobs = [CampaignJob(plant="panda", controller=c, scenario="joint_step", seed=s, duration=0.3, settle_from=0.1)
            for s in (7, 8) for c in ("smc", "impedance")]
    rows = execute(jobs[::-1][1:] + [jobs[-1]], workers=1, progress=False)  # seeds interleaved in the list
    assert [(r["controller"], r["seed"]) for r in rows] == [("smc", 8), ("impedance", 7), ("smc", 7), ("impedance", 8)]
    assert (cache.built, cache.reused) == (2, 2)
    monkeypatch.setattr(offline_panda, "worker_plants", offline_panda.PlantCache)  # a fresh plant for every job
    assert _strip(rows) == _strip(execute(jobs[::-1][1:] + [jobs[-1]], workers=1, progress=False))


def test_campaign_command_writes_json_and_table(tmp_path):
    from adbsmc_ros.cli import main

    path = tmp_path / "c.json"
    rc = main(["campaign", "--plant", "panda", "--controllers", "smc,impedance_ed", "--scenarios", "joint_step",
               "--seeds", "2", "--duration", "1.2", "--workers", "1", "--json", str(path), "--out",
               str(tmp_path / "out"), "--no-progress"])
    assert rc == 0
    doc = json.loads(path.read_text())
    entries = [d for d in doc if "controller" in d]
    assert {(d["controller"], d["scenario"]) for d in entries} == {("smc", "joint_step"), ("impedance_ed", "joint_step")}
    for d in entries:
        assert d["n"] == 2 and set(d["whole_rmse"]) >= {"mean", "std", "ci95"} and "settled_rmse" in d
        assert "max_abs" in d
    assert doc[-1]["paired"][0]["reference"] == "smc"
    assert (tmp_path / "out" / "table.md").read_text().count("SMC (reconstructed)") >= 2
    assert "damps ė" in (tmp_path / "out" / "table.md").read_text()  # the impedance form is labelled
    assert (tmp_path / "out" / "panda_settled_rmse.png").stat().st_size > 1000


def test_bad_campaign_input_is_a_clear_error(capsys):
    from adbsmc_ros.cli import main

    assert main(["campaign", "--plant", "twolink", "--controllers", "impedance", "--seeds", "2"]) == 2
    assert main(["campaign", "--plant", "panda", "--scenarios", "case_one", "--seeds", "2"]) == 2
    assert main(["campaign", "--plant", "panda", "--seeds", "1"]) == 2
    err = capsys.readouterr().err
    assert "impedance" in err and "case_one" in err and "--seeds" in err


def test_claim_verdicts_combine_the_pairs():
    """tools/paper_claims.py: 'holds' only if ADBSMC is better than each of the named controllers."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("paper_claims", Path(REPO) / "tools" / "paper_claims.py")
    pc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pc)

    def doc(verdicts):
        pairs = [{"scenario": "case_one", "metric": "whole_rmse", "other": o, "verdict": v} for o, v in verdicts.items()]
        return {"twolink": {"paired": pairs, "meta": {}}}

    first = lambda d: pc.verdicts(d)[0]["verdict"]  # noqa: E731  (claim 5.1a: case_one, whole_rmse)
    better = "reference better"
    assert first(doc({"smc": better, "t2f_sfosmc": better, "aismc": better})) == "holds"
    assert first(doc({"smc": better, "t2f_sfosmc": "not distinguishable", "aismc": better})) == "not distinguishable"
    assert first(doc({"smc": better, "t2f_sfosmc": "not distinguishable", "aismc": "other better"})) == "does not hold"


def test_recovery_pairs_with_infinite_values_use_the_sign_test():
    """Reference recovers (finite), the other never does (inf) on all 6 seeds: exact two-sided sign test
    p = 2 · 0.5⁶ = 0.03125 < 0.05 → reference better; 5 seeds: p = 0.0625 → not distinguishable."""
    def rows(n):
        return ([{"controller": "a", "scenario": "x", "seed": i, "recovery_s": 0.1 * (i + 1)} for i in range(n)]
                + [{"controller": "b", "scenario": "x", "seed": i, "recovery_s": float("inf")} for i in range(n)])

    (p6,) = paired(rows(6), "a", ["a", "b"], ["x"], metric="recovery_s")
    assert p6["verdict"] == "reference better" and "p = 0.0312" in p6["test"] and p6["win_fraction"] == 1.0
    (p5,) = paired(rows(5), "a", ["a", "b"], ["x"], metric="recovery_s")
    assert p5["verdict"] == "not distinguishable" and "p = 0.0625" in p5["test"]
