"""``adbsmc golden``: the golden bag set in ``test/data/golden/`` — record it, or check today's code against it.

::

    adbsmc golden record [--update] [--only NAME ...]    record the missing bags (--update: re-record all)
    adbsmc golden check [BAG ...] [--config FILE] [--replay]   closed-loop check (exit 1 on a regression)

The set: ADBSMC and every baseline on ``joint_step`` and ``impact``, lockstep graph runs (``adbsmc
run``) of :data:`DURATION` s, of which the bag keeps :data:`KEEP` (states and commands, as a robot user
records them) beside metrics, run and provenance files. The check re-runs each scenario closed loop
with the offline runner (the lockstep graph equals it bit for bit) and compares q, q̇ and τ per joint
against :data:`TOLERANCES`; ``--replay`` also replays each bag open loop through a fresh controller
node. When and how to re-record: docs/testing.md.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.params import ParameterError

from adbsmc_ros.report import outputs

__all__ = ["GOLDEN_DIR", "SET", "DURATION", "KEEP", "TOLERANCES", "record", "check", "compare_run", "filter_bag",
           "command", "RECORD_COMMAND"]

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GOLDEN_DIR = os.path.join(REPO, "test", "data", "golden")
CONTROLLERS = ("adbsmc", "smc", "aismc", "t2f_sfosmc", "impedance", "ctpd")
SCENARIOS = ("joint_step", "impact")
SET = tuple((c, s) for c in CONTROLLERS for s in SCENARIOS)
DURATION = 3.3  # s: covers the 3.1 s event and 0.2 s after it (the 50 ms impact, the step's transient)
#: Topics kept: what the controller reads and what it answered. The reference (a pure function of t
#: and the config: read_run recomputes it from run.json) and /clock (= the state stamps in lockstep)
#: are left out, and so is /joint_states' effort (τ_J, which no controller reads): float64 samples do
#: not compress, and q, q̇, τ alone are ~0.6 MB per 3.3 s bag, 12 bags.
KEEP = ("/joint_states", "/effort_controller/commands")
DROP_FIELDS = {"/joint_states": ("effort",)}
RECORD_COMMAND = "adbsmc golden record --update"

#: Maximum allowed |today − golden| per topic and field. The check re-runs the same floating-point
#: pipeline (lockstep graph = offline, bit for bit): the deviation is 0 on the same libraries and CPU.
#: The allowances leave room for last-bit differences (a BLAS or CPU-dispatch change, a faster but
#: reordered implementation: ~1e-16 relative per step, which a stable loop does not amplify past
#: ~1e-12) and stay far below any control effect: the tracking error is ~1e-4 rad, and a 1e-6 rad
#: state or a 1e-3 N·m command change is a failure (test/unit/commands/test_golden.py). τ and q̇ get 100× q's
#: allowance: the loop's gain from q to τ is ~1e2–1e3 N·m/rad.
TOLERANCES = {
    "/joint_states": {"position": 1e-9, "velocity": 1e-7},           # rad, rad/s
    "/effort_controller/commands": {"data": 1e-7},                   # N·m
}


#: graph runs tried per bag: on a loaded machine (load ~13 on 2 cores) the recorder missed a step in
#: ~1 of 6 runs (the command link is KEEP_LAST 1, as ros2_control needs; a starved reader loses samples)
ATTEMPTS = 4


class IncompleteRun(RuntimeError):
    """The graph run behind a golden bag missed a step (flagged by run_graph): it is not recorded."""


def _name(controller: str, scenario: str) -> str:
    return f"{controller}_{scenario}"


def golden_bags(root: str = GOLDEN_DIR) -> list[str]:
    """The bag folders of the set that exist, in :data:`SET` order."""
    out = []
    for c, s in SET:
        bag = os.path.join(root, _name(c, s), "bag")
        if os.path.isdir(bag):
            out.append(bag)
    return out


# -- recording ------------------------------------------------------------------------------------------

def filter_bag(src: str, dst: str, topics=KEEP, drop_fields=None) -> dict:
    """Copy ``topics`` of bag ``src`` into a new zstd-compressed MCAP bag ``dst`` — log times, definitions
    and offered QoS unchanged, messages byte for byte except the array fields listed in ``drop_fields``
    (``{topic: (field, ...)}``, emptied and re-serialised); return the per-topic counts."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    drop_fields = drop_fields or {}
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

    from adbsmc_ros.ros.bag_io import close_as_jazzy

    counts = {}
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    try:
        with Reader(src) as reader:
            conns = {}
            for c in reader.connections:
                if c.topic in topics:
                    conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=None, msgdef=c.msgdef.data,
                                                        rihs01=c.digest, serialization_format="cdr",
                                                        offered_qos_profiles=c.ext.offered_qos_profiles)
            for c, stamp, raw in reader.messages(connections=[c for c in reader.connections if c.id in conns]):
                if c.topic in drop_fields:
                    msg = ts.deserialize_cdr(raw, c.msgtype)
                    for f in drop_fields[c.topic]:
                        setattr(msg, f, np.zeros(0, dtype=getattr(msg, f).dtype))
                    raw = ts.serialize_cdr(msg, c.msgtype)
                writer.write(conns[c.id], stamp, raw)
                counts[c.topic] = counts.get(c.topic, 0) + 1
            custom = _custom_data(src)
            if "adbsmc.repeats_skipped" in custom:
                writer.set_custom_data("adbsmc.repeats_skipped", str(custom["adbsmc.repeats_skipped"]))
    except BaseException:
        try:
            writer.close()
        except OSError:  # (its disk full too: the first error is the one to report)
            pass
        raise
    close_as_jazzy(writer)
    return counts


def _custom_data(bag: str) -> dict:
    import yaml

    with open(os.path.join(bag, "metadata.yaml"), encoding="utf-8") as fh:
        return yaml.safe_load(fh)["rosbag2_bagfile_information"].get("custom_data") or {}


def _git(*args) -> str:
    try:
        return subprocess.run(["git", "-C", REPO, *args], capture_output=True, text=True, timeout=30).stdout.strip()
    except Exception:
        return ""


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for p in ("numpy", "pin", "mujoco", "rosbags", "ros-jazzy-rclpy", "mcap"):
        try:
            out[p] = version(p)
        except PackageNotFoundError:
            out[p] = None
    return out


def record_one(controller: str, scenario: str, root: str = GOLDEN_DIR, duration: float = DURATION, log=print) -> dict:
    """One lockstep graph run → ``root/<controller>_<scenario>/`` (bag, metrics, run, provenance)."""
    from adbsmc_ros.graph.run import run_graph

    out = os.path.join(root, _name(controller, scenario))
    if os.path.isdir(out):  # replaced only once its successor is complete
        outputs.kept(out, f"the previous golden bag {_name(controller, scenario)}, unchanged")
    with tempfile.TemporaryDirectory(prefix="adbsmc_golden_") as tmp:
        t0 = time.monotonic()
        try:
            result = run_graph(controller, scenario, duration, "lockstep", tmp, log=None, plots_on=False)
        finally:
            outputs.forget(tmp)  # a temporary run: nothing of it is kept
        if not result.info.get("complete", False):
            raise IncompleteRun(f"{_name(controller, scenario)}: the graph run is incomplete "
                               f"({result.info.get('problems')}); not recorded")
        staging = out + ".new"
        shutil.rmtree(staging, ignore_errors=True)
        with outputs.writing(staging, record=False):  # a failure: the staging folder removed, `out` untouched
            os.makedirs(staging)
            counts = filter_bag(os.path.join(tmp, "bag"), os.path.join(staging, "bag"), KEEP, DROP_FIELDS)
        steps = int(round(duration / 0.001))
        if any(counts.get(t, 0) != steps for t in KEEP):
            # the command link is KEEP_LAST 1 (what ros2_control needs): a recorder starved of CPU can miss
            # a command the bridge got; such a bag is not a faithful record
            shutil.rmtree(staging, ignore_errors=True)
            raise IncompleteRun(f"{_name(controller, scenario)}: the bag holds {counts} for {steps} steps")
        with outputs.writing(staging, record=False):
            for f in ("metrics.json", "run.json"):
                shutil.copy(os.path.join(tmp, f), os.path.join(staging, f))
        wall = time.monotonic() - t0
    commit = _git("rev-parse", "HEAD")
    dirty = bool(_git("status", "--porcelain", "--", ".", ":!test/data/golden"))
    prov = {
        "command": RECORD_COMMAND + f" --only {_name(controller, scenario)}",
        "set_command": RECORD_COMMAND,
        "how": "adbsmc run --timing lockstep (run_graph): bridge, controller, injector, recorder as processes; "
               f"topics {list(KEEP)} kept, fields dropped {DROP_FIELDS}",
        "commit": commit + (" (with uncommitted changes)" if dirty else ""),
        "controller": controller, "scenario": scenario, "duration_s": duration, "config": "config/panda.yaml",
        "messages": counts, "versions": _versions(), "tolerances": TOLERANCES,
        "recorded_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    with outputs.writing(staging, record=False):
        outputs.write_json(os.path.join(staging, "provenance.json"), prov, indent=2, newline=True)
    shutil.rmtree(out, ignore_errors=True)
    os.replace(staging, out)
    outputs.forget(staging)
    outputs.kept(out, f"the golden bag {_name(controller, scenario)}")
    log(f"  {_name(controller, scenario)}: {counts.get('/joint_states', 0)} states, "
        f"{_dir_size(out) / 1e6:.2f} MB, {wall:.1f} s")
    return prov


def _dir_size(path: str) -> int:
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path) for f in fs)


def record(update: bool = False, only=None, root: str = GOLDEN_DIR, log=print) -> int:
    todo = [(c, s) for c, s in SET if not only or _name(c, s) in only]
    if only:
        unknown = set(only) - {_name(c, s) for c, s in SET}
        if unknown:
            raise ParameterError(f"unknown golden bag(s) {sorted(unknown)}; the set: {[_name(c, s) for c, s in SET]}")
    outputs.makedirs(root)
    done = 0
    for i, (c, s) in enumerate(todo, 1):
        if os.path.isdir(os.path.join(root, _name(c, s))) and not update:
            log(f"[{i}/{len(todo)}] {_name(c, s)}: exists (use --update to re-record)")
            continue
        log(f"[{i}/{len(todo)}] recording {_name(c, s)} ({DURATION:g} s, lockstep graph)")
        for attempt in range(1, ATTEMPTS + 1):  # an incomplete run (a step missing from the bag) is never kept
            try:
                record_one(c, s, root, log=log)
                break
            except IncompleteRun as exc:
                if attempt == ATTEMPTS:
                    raise
                log(f"  {exc}; trying again")
        done += 1
    log(f"golden set: {done} recorded, {_dir_size(root) / 1e6:.2f} MB in {os.path.relpath(root)}")
    return 0


# -- checking -------------------------------------------------------------------------------------------

def read_golden(bag: str) -> dict:
    """A golden bag as a RunResult (:func:`~adbsmc_ros.report.bags.read_run`: states by stamp,
    repeats skipped, commands by step tag) and its provenance."""
    from adbsmc_ros.report.bags import read_run

    folder = os.path.dirname(os.path.abspath(bag))
    path = os.path.join(folder, "provenance.json")
    if not os.path.isfile(path):
        raise ParameterError(f"{bag}: no provenance.json beside it — not a golden bag (see `adbsmc golden record`)")
    with open(path, encoding="utf-8") as fh:
        prov = json.load(fh)
    run = read_run(bag, prov["controller"], prov["scenario"], internals_topic=None, truth_topic=None)
    return {"prov": prov, "run": run, "names": list(run.joint_names)}


def compare_run(golden: dict, now) -> dict:
    """Per topic and field: the per-joint max |now − golden| (inf where a sample is missing: a failure)."""
    g = golden["run"]
    out = {}
    if g.t.size != now.t.size:
        out[("samples", "count")] = np.array([np.inf])
    n = min(g.t.size, now.t.size)
    pairs = {("/joint_states", "position"): (now.q, g.q), ("/joint_states", "velocity"): (now.dq, g.dq),
             ("/effort_controller/commands", "data"): (now.tau, g.tau)}
    for key, (a, b) in pairs.items():
        d = np.abs(np.asarray(a[:n]) - np.asarray(b[:n]))
        out[key] = np.where(np.isnan(d).any(axis=0), np.inf, np.nanmax(np.where(np.isnan(d), 0.0, d), axis=0))
    return out


def _table(name: str, devs: dict, joints) -> tuple[str, bool]:
    lines = [f"{name}:", "  " + f"{'topic / field':42s} {'tol':>8s}  " + " ".join(f"{j[-6:]:>9s}" for j in joints)]
    ok = True
    for (topic, field), dev in devs.items():
        if topic == "samples":
            if np.any(dev > 0):
                lines.append("  sample count differs from the golden bag's")
                ok = False
            continue
        tol = TOLERANCES[topic][field]
        bad = bool(np.any(~(dev <= tol)))
        ok &= not bad
        lines.append(f"  {topic + ' ' + field:42s} {tol:8.0e}  " + " ".join(f"{v:9.2e}" for v in dev)
                     + ("   REGRESSION" if bad else ""))
    return "\n".join(lines), ok


@dataclass(frozen=True)
class Rerun:
    """One golden bag's closed-loop re-run: what to run."""

    controller: str
    scenario: str
    duration: float
    config: str | None


@dataclass(frozen=True)
class RerunResult:
    """A re-run's RunResult and its wall time, s."""

    run: object
    wall_s: float


def _offline(job: Rerun) -> RerunResult:
    """One closed-loop re-run (in a worker process)."""
    from adbsmc_ros.offline.panda import run_offline

    t0 = time.monotonic()
    run = run_offline(job.controller, job.scenario, duration=job.duration, config=job.config)
    return RerunResult(run=run, wall_s=time.monotonic() - t0)


def check(bags=None, config: str | None = None, replay: bool = False, log=print, workers: int = 2) -> int:
    """Check each golden bag (default: the whole set) closed loop against today's code; 0 if all pass.
    The re-runs go to ``workers`` processes (1: in this process)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    bags = list(bags) if bags else golden_bags()
    if not bags:
        log(f"no golden bags in {GOLDEN_DIR}: record them with `{RECORD_COMMAND}`")
        return 1
    bags = [b if os.path.basename(os.path.normpath(b)) == "bag" or not os.path.isdir(os.path.join(b, "bag"))
            else os.path.join(b, "bag") for b in bags]
    goldens = [read_golden(b) for b in bags]
    jobs = [Rerun(controller=g["prov"]["controller"], scenario=g["prov"]["scenario"], duration=g["prov"]["duration_s"],
                  config=config) for g in goldens]
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            runs = list(pool.map(_offline, jobs))
    else:
        runs = [_offline(job) for job in jobs]
    failed = []
    for i, (bag, g, rerun) in enumerate(zip(bags, goldens, runs), 1):
        name = _name(g["prov"]["controller"], g["prov"]["scenario"])
        text, ok = _table(f"[{i}/{len(bags)}] {name} (closed loop, offline runner, {rerun.wall_s:.1f} s)",
                          compare_run(g, rerun.run), g["names"])
        log(text)
        if replay:
            from adbsmc_ros.regression.replay import replay_bag

            rep = replay_bag(bag, config=config, log=None)
            log(rep.text)
            ok &= rep.ok
        if not ok:
            failed.append(name)
    if failed:
        log(f"REGRESSION in {len(failed)} of {len(bags)} golden bag(s): {', '.join(failed)}.\n"
            f"If the change is intended, re-record the set with `{RECORD_COMMAND}` and say so in the commit.")
        return 1
    log(f"golden check: {len(bags)} bag(s) reproduced within tolerance")
    return 0


# -- CLI ------------------------------------------------------------------------------------------------

def command(args) -> int:
    if args.action == "record":
        return record(update=args.update, only=args.only)
    return check(args.bags, config=args.config, replay=args.replay, workers=args.workers)
