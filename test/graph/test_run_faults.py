"""Faults of ``adbsmc run``, one node at a time (issue 16, item 5; docs/safety.md "Faults").

Real graphs through :func:`run_graph` (lockstep). SIGKILL of the bridge, the controller, the injector or
the recorder mid-run: the run stops, the others are stopped cleanly, the run is flagged incomplete naming
the node, and the bag holds every state up to the kill minus at most one flush period — for a killed
recorder an MCAP without summary and without metadata.yaml, which ``adbsmc report`` and ``adbsmc
replay`` read all the same. And a disk that fills while recording (a small tmpfs the test mounts; root
only): one clear error naming the bag's path, the run flagged incomplete, no crash in any other node.

"Up to the kill minus one flush period" is checked without a wall-clock rate: the node is killed only
once the recorder has logged a sim time X and then two more progress lines (its loop has flushed since it
wrote X's batch, see ``_killer``); every state with stamp ≤ X must then be in the bag.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

DT = 0.001
DURATION = 60.0  # s of sim time: the kill (or the full disk) always comes first, at any lockstep speed — the run
#                  stops there (3 s ended before the kill once lockstep ran at ~1200 steps/s on an idle machine)
FLUSH = 1.0  # s: the recorder's flush_period (its default and its upper bound)
KILL_AFTER = 0.3  # s of sim time the recorder must have logged first


def _recorded_sim_times(g) -> list[float]:
    return [float(x) for x in re.findall(r"progress: sim time ([0-9.]+) s", g.nodes["recorder"].output())]


def _killer(node: str):
    """run_graph's monitor: SIGKILL ``node`` once the recorder logged sim time X ≥ KILL_AFTER and then two more
    progress lines; ``state["x"]`` = X. The recorder's loop takes, logs progress, then flushes when a flush
    period is due, and progress_period = flush_period: the second line after X's comes from a loop turn after
    the flush that wrote X's batch — whatever the load did to the recorder's schedule (a wall-clock margin
    would not hold for a recorder starved of CPU)."""
    state: dict = {}

    def monitor(g, when):
        if when != "poll" or "killed" in state:
            return
        times = _recorded_sim_times(g)
        if "x" not in state:
            for i, x in enumerate(times):
                if x >= KILL_AFTER:
                    state["x"], state["line"] = x, i
                    break
            return
        if len(times) >= state["line"] + 3:
            g.signal(node, signal.SIGKILL)
            state["killed"] = True
    return monitor, state


def _run(tmp_path, monitor=None, **kw):
    from adbsmc_ros.graph.run import run_graph

    return run_graph("adbsmc", "joint_step", DURATION, "lockstep", str(tmp_path / "run"), log=None, plots_on=False,
                     monitor=monitor, bridge_params={"command_timeout": 1.0}, **kw)


def _state_steps(bag) -> np.ndarray:
    from adbsmc_ros.report.bags import read_topics

    states = read_topics(str(bag), ["/joint_states"])["/joint_states"]
    return np.unique([round((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) / 1e6) for m in states])


def _no_traceback(tmp_path, nodes):
    for n in nodes:
        text = (tmp_path / "run" / "logs" / f"{n}.log").read_text(encoding="utf-8", errors="replace")
        assert "Traceback" not in text, f"{n} crashed:\n{text[-2000:]}"


@pytest.mark.parametrize("node", ["bridge", "controller", "injector", "recorder"])
def test_a_node_killed_mid_run_stops_the_run_flagged_with_the_bag_up_to_the_kill(tmp_path, node):
    monitor, state = _killer(node)
    result = _run(tmp_path, monitor)
    assert state.get("killed"), "the run ended before the node was killed; raise DURATION"
    info = result.info
    assert not info["complete"]
    assert any(p.startswith(f"{node} exited with -9 mid-run") for p in info["problems"]), info["problems"]
    # every state up to the recorder's sim time X (one flush period before the kill) is in the bag, from step 0
    steps = _state_steps(tmp_path / "run" / "bag")
    x_step = int(round(state["x"] / DT))
    assert steps[0] == 0 and steps[-1] >= x_step, (steps[:3], steps[-1], x_step)
    assert np.array_equal(steps[: x_step + 1], np.arange(x_step + 1)), "a state before the kill is missing"
    # the others were stopped cleanly (their SIGINT paths ran: no traceback; the bridge wrote its summary)
    others = [n for n in ("bridge", "controller", "injector", "recorder") if n != node]
    _no_traceback(tmp_path, others)
    if node != "bridge":
        assert (tmp_path / "run" / "bridge.json").exists()
    if node == "recorder":  # an MCAP without summary, no metadata.yaml: read from its complete chunks
        bag = tmp_path / "run" / "bag"
        assert not (bag / "metadata.yaml").exists()
        assert info["bag_unclosed"]["messages"] > 0
        env = {**os.environ, "PYTHONWARNINGS": "ignore"}
        rep = subprocess.run([sys.executable, "-m", "adbsmc_ros.cli", "report", str(bag), "--no-plots"],
                             capture_output=True, text=True, timeout=300, env=env)
        assert rep.returncode == 0 and "RMSE" in rep.stdout, rep.stdout[-2000:] + rep.stderr[-2000:]
        assert "never closed" in rep.stderr
        rpl = subprocess.run([sys.executable, "-m", "adbsmc_ros.cli", "replay", str(bag), "--max-states", "100"],
                             capture_output=True, text=True, timeout=300, env=env)
        assert rpl.returncode == 0, rpl.stdout[-2000:] + rpl.stderr[-2000:]


def _mount_tmpfs(path, size: str) -> str | None:
    """Mount a tmpfs of ``size`` at ``path``; None if this machine does not let us (not root, no mount)."""
    os.makedirs(path, exist_ok=True)
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True,
                           text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"mount failed: {exc}"
    return None if r.returncode == 0 else f"mount refused: {r.stderr.strip()}"


def test_a_disk_that_fills_while_recording_is_one_clear_error_and_an_incomplete_run(tmp_path):
    disk = tmp_path / "disk"
    why = _mount_tmpfs(disk, "256k")  # a few hundred steps of the graph's ten topics
    if why is not None:
        pytest.skip(f"cannot mount a small tmpfs here ({why}); needs root, as CI has")
    from adbsmc_ros.graph.supervisor import GraphError

    try:
        bag = disk / "bag"
        try:
            result = _run(tmp_path, bag_path=str(bag))
        except GraphError as exc:  # what fitted holds no reference yet: the run fails with the same reasons
            assert "recorder exited with 4" in str(exc) and str(bag) in str(exc), str(exc)
            result = None
        meta = json.loads((tmp_path / "run" / "run.json").read_text())
        assert meta["complete"] is False  # flagged either way
        rec = [p for p in meta["problems"] if p.startswith("recorder exited with 4")]
        assert rec, meta["problems"]
        assert f"cannot write the bag {bag}" in rec[0] and "No space left on device" in rec[0], rec[0]
        if result is not None:
            assert result.info["bag_unclosed"]["messages"] > 0 and result.t.size > 0  # what fitted is read back
        _no_traceback(tmp_path, ["bridge", "controller", "injector", "recorder"])  # no crash anywhere
        assert (tmp_path / "run" / "bridge.json").exists()  # the bridge ended cleanly (SIGINT: its summary)
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True, timeout=60)


@pytest.mark.graph
def test_adbsmc_run_on_a_disk_that_fills_is_one_clear_error_exit_4_and_a_readable_bag(tmp_path):
    """``adbsmc run --out`` on a 3 MB tmpfs (issue 23, item 5): everything — the bag, run.json, the bridge's
    summary, the logs — on the disk that fills. The recorder stops (exit 4), then ``adbsmc run`` itself
    meets the full disk writing its outputs: one line naming the path and what was kept, exit 4, no
    traceback, no ``done:`` line, no half file; the bag it names is readable up to the step it names."""
    from adbsmc_ros.report.bags import read_run
    from adbsmc_ros.report.outputs import EXIT_CODE

    disk = tmp_path / "disk"
    why = _mount_tmpfs(disk, "3m")  # ~1 s of the graph's topics
    if why is not None:
        pytest.skip(f"cannot mount a small tmpfs here ({why}); needs root, as CI has")
    try:
        out = disk / "run"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.run([sys.executable, "-m", "adbsmc_ros.cli", "run", "--controller", "adbsmc", "--scenario",
                            "joint_step", "--duration", str(DURATION), "--out", str(out)],
                           capture_output=True, text=True, timeout=900, env=env)
        assert p.returncode == EXIT_CODE, p.stdout[-3000:] + p.stderr[-3000:]
        assert "Traceback" not in p.stderr, p.stderr[-3000:]
        lines = [x for x in p.stderr.splitlines() if x.strip()]
        assert len(lines) == 1, p.stderr
        m = re.fullmatch(r"adbsmc run: cannot write (\S+): No space left on device \(errno 28\); kept: (.*)", lines[0])
        assert m, lines[0]
        failed, kept = m.group(1), m.group(2)
        assert failed.startswith(str(out) + os.sep), failed
        assert not re.search(r"^\s*done:", p.stdout, re.M), p.stdout[-2000:]  # not told as a run that finished
        assert "recorder exited with 4" in p.stdout and "cannot write the bag" in p.stdout, p.stdout[-2000:]
        # nothing half: no temporary of ours, none of the bridge's (it failed cleanly too)
        left = [f for f in os.listdir(out) if f.startswith(".") or f.endswith(".tmp")]
        assert not left, left
        meta = json.loads((out / "run.json").read_text())  # run.json, if kept, says the run is incomplete
        assert meta["complete"] is False
        bridge_log = (out / "logs" / "bridge.log").read_text(errors="replace")
        assert "Traceback" not in bridge_log, bridge_log[-2000:]
        # the bag named in the message is read up to the step named there, as an unclosed bag
        k = re.search(r"the bag up to step (\d+) \(t = ([0-9.]+) s, (\d+) samples\), readable as an unclosed bag",
                      kept)
        assert k, kept
        result = read_run(str(out / "bag"), "adbsmc", "joint_step", control_dt=DT)
        assert result.info["bag_unclosed"]["messages"] > 0
        assert result.t.size == int(k.group(3)) and int(round(result.t[-1] / DT)) == int(k.group(1))
        assert result.t.size > 100  # some hundred steps fit the 3 MB before it filled
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True, timeout=60)
