"""A full disk is one clear error everywhere (issue 23, item 5; docs/commands.md "Exit codes").

The shared mechanism (:mod:`adbsmc_ros.report.outputs`): a file is complete under its name or absent, a
failed write is an ``OutputError`` naming the path and what was kept, which ``adbsmc_ros.cli.main`` turns
into one line on stderr and exit 4. Then each command that writes outputs, through the CLI, with its
smallest inputs: the disk "fills" at one chosen file — ``_full_at`` makes the write of that file raise
ENOSPC after half a file (the helper's temporary) was written, as a filling disk does — or, where the writer
is not ours (ffmpeg in ``render``, rosbags in ``golden record``), a real tmpfs that is full (root only;
skipped with the reason otherwise). The end-to-end ``adbsmc run`` on a 3 MB tmpfs: test_run_faults.py.
"""
from __future__ import annotations

import errno
import gc
import glob
import json
import os
import shutil
import subprocess
import types

import pytest

from helpers.paths import DATA
from adbsmc_ros.cli import main
import adbsmc_ros.report.outputs as outputs

GOLDEN = os.path.join(DATA, "golden")
BAG = os.path.join(GOLDEN, "adbsmc_joint_step", "bag")
NOSPACE = "No space left on device (errno 28)"


def _full_at(monkeypatch, name: str) -> list:
    """The disk fills while ``name`` (a basename) is written through the helpers: half of it reaches the
    temporary file, then ENOSPC. Returns the list of paths where it hit."""
    real = outputs._atomic
    hits = []

    def atomic(path, write, *a, **kw):
        if os.path.basename(path) == name:
            def write(tmp):  # noqa: F811 - the filling disk instead of the real writer
                with open(tmp, "w", encoding="utf-8") as fh:
                    fh.write('{"half": ')
                hits.append(path)
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), tmp)
        return real(path, write, *a, **kw)

    monkeypatch.setattr(outputs, "_atomic", atomic)
    return hits


def _one_clear_line(capsys, cmd: str, path) -> str:
    """stderr is one line ``adbsmc CMD: cannot write PATH: No space left on device (errno 28); kept: …``."""
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"adbsmc {cmd}: cannot write {os.path.abspath(path)}: {NOSPACE}; kept: "), lines[0]
    return lines[0].split("; kept: ", 1)[1]


def _no_partials(folder):
    left = [p for p in glob.glob(os.path.join(str(folder), "**", ".*.partial*"), recursive=True)]
    assert not left, left


# -- the mechanism -------------------------------------------------------------------------------------

def test_a_failed_write_leaves_nothing_half_and_names_what_was_kept(tmp_path, monkeypatch):
    outputs.reset()
    a = outputs.write_json(tmp_path / "a.json", {"x": 1})
    (tmp_path / "b.md").write_text("a previous run's table\n")  # to be replaced: must not survive as this run's
    _full_at(monkeypatch, "b.md")
    with pytest.raises(outputs.OutputError) as ei:
        outputs.write_text(tmp_path / "b.md", "this run's table\n")
    e = ei.value
    assert e.path == str(tmp_path / "b.md") and e.reason == NOSPACE  # the path asked for, not its temporary
    assert e.kept == "a.json" and str(e) == f"cannot write {tmp_path / 'b.md'}: {NOSPACE}; kept: a.json"
    assert json.loads(open(a).read()) == {"x": 1}
    assert not (tmp_path / "b.md").exists()  # neither half of the new one nor the stale old one
    _no_partials(tmp_path)


def test_keep_previous_keeps_a_file_written_to_stay_true(tmp_path, monkeypatch):
    outputs.reset()
    outputs.write_json(tmp_path / "run.json", {"complete": False}, "run.json (flagged incomplete)")
    _full_at(monkeypatch, "run.json")
    with pytest.raises(outputs.OutputError) as ei:
        outputs.write_json(tmp_path / "run.json", {"complete": True}, keep_previous=True)
    assert json.loads((tmp_path / "run.json").read_text()) == {"complete": False}
    assert ei.value.kept == "run.json (flagged incomplete)"
    _no_partials(tmp_path)


def test_kept_lists_the_notes_and_counts_the_rest(tmp_path):
    outputs.reset()
    assert outputs.kept_text() == "nothing (no output was complete yet)"
    outputs.kept(tmp_path / "bag", "the bag up to step 7")
    for i in range(20):
        outputs.kept(tmp_path / f"f{i}.png")
    text = outputs.kept_text(str(tmp_path / "x.json"))
    listed = outputs.MAX_LISTED - 1
    assert text.startswith("the bag up to step 7, ") and text.endswith(f"and {20 - listed} earlier complete file(s)")
    assert "f19.png" in text and "f0.png" not in text


def test_writing_turns_any_oserror_into_one_output_error_and_removes_the_half(tmp_path):
    outputs.reset()
    target = tmp_path / "video.mp4"
    with pytest.raises(outputs.OutputError) as ei:
        with outputs.writing(str(target)):
            target.write_bytes(b"half")
            open(tmp_path / "not_a_dir" / "x", "w")  # FileNotFoundError: any OSError, not only ENOSPC
    assert ei.value.path == str(tmp_path / "not_a_dir" / "x") and "errno 2" in ei.value.reason
    assert not target.exists()


def test_the_write_failure_is_found_behind_wrappers_and_in_child_messages():
    try:
        try:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        except OSError as inner:
            raise RuntimeError("StorageInternalError: an exception is raised during the commit") from inner
    except RuntimeError as wrapped:
        assert outputs.reason_of(wrapped) == NOSPACE
    assert outputs.reason_of(RuntimeError("(sqlite3.OperationalError) database or disk is full")).startswith(
        "No space left on device (errno 28; SQLite")
    assert outputs.reason_in_text("[out#0/mp4] Error: No space left on device") == NOSPACE
    assert outputs.reason_of(ValueError("bad value")) is None
    assert outputs.is_output_failure(OSError(errno.EROFS, "ro")) and not outputs.is_output_failure(
        FileNotFoundError(errno.ENOENT, "input"))


def test_an_oserror_reading_an_input_is_not_reported_as_an_output_failure(tmp_path, capsys):
    rc = main(["report", str(tmp_path / "no_such_bag"), "--out", str(tmp_path / "o")])
    assert rc == 2 and "cannot write" not in capsys.readouterr().err


def test_the_bridge_summary_fails_cleanly(tmp_path, capsys):
    from adbsmc_ros.nodes.bridge_face import EXIT_WRITE_FAILED, BridgeFace

    fake = types.SimpleNamespace(summary=lambda: {"steps": 3}, node=types.SimpleNamespace(get_name=lambda: "mujoco_bridge"))
    (tmp_path / "file").write_text("")
    path = tmp_path / "file" / "bridge.json"  # its folder is a file: an OSError (File exists, from makedirs)
    assert BridgeFace.write_summary(fake, str(path)) is False and EXIT_WRITE_FAILED == 4
    err = capsys.readouterr().err
    assert err == (f"mujoco_bridge: error: cannot write the summary {path}: File exists (errno 17); "
                   "the loop was not affected\n")
    ok = tmp_path / "ok" / "bridge.json"
    assert BridgeFace.write_summary(fake, str(ok)) is True and json.loads(ok.read_text()) == {"steps": 3}
    assert not os.path.exists(str(ok) + ".tmp")


# -- each command --------------------------------------------------------------------------------------

def test_report(tmp_path, monkeypatch, capsys):
    out = tmp_path / "rep"
    _full_at(monkeypatch, "torques.png")
    assert main(["report", BAG, "--out", str(out)]) == outputs.EXIT_CODE
    kept = _one_clear_line(capsys, "report", out / "torques.png")
    assert kept == "metrics.json, table.md, tracking.png"
    assert json.loads((out / "metrics.json").read_text())[0]["controller"] == "adbsmc"
    assert not (out / "torques.png").exists()
    _no_partials(out)


def test_compare(tmp_path, monkeypatch, capsys):
    out = tmp_path / "cmp"
    _full_at(monkeypatch, "table.md")
    rc = main(["compare", "--scenario", "joint_step", "--duration", "1.1", "--controllers", "smc", "--workers", "1",
               "--offline", "--out", str(out)])
    assert rc == outputs.EXIT_CODE
    assert _one_clear_line(capsys, "compare", out / "table.md") == "metrics.json"
    assert [m["controller"] for m in json.loads((out / "metrics.json").read_text())] == ["smc"]
    _no_partials(out)


def test_campaign_keeps_runs_json_and_the_rest_is_rebuilt_from_it(tmp_path, monkeypatch, capsys):
    out = tmp_path / "camp"
    args = ["campaign", "--plant", "panda", "--controllers", "smc", "--scenarios", "joint_step", "--seeds", "2",
            "--duration", "1.1", "--workers", "1", "--no-progress", "--out", str(out)]
    _full_at(monkeypatch, "campaign.json")
    assert main(args) == outputs.EXIT_CODE
    kept = _one_clear_line(capsys, "campaign", out / "campaign.json")
    runs = out / "runs.json"
    assert kept == f"runs.json (every run: the rest is rebuilt by adding --from-runs {runs})"
    assert len(json.loads(runs.read_text())) == 2 and not (out / "table.md").exists()
    monkeypatch.undo()  # the disk has room again: the note's command rebuilds without running
    assert main(args + ["--from-runs", str(runs)]) == 0
    assert json.loads((out / "campaign.json").read_text())["meta"]["seeds"] == 2


def test_tune_keeps_its_study(tmp_path, monkeypatch, capsys):
    out = tmp_path / "tune"
    _full_at(monkeypatch, "heldout.json")
    rc = main(["tune", "--controller", "ctpd", "--plant", "twolink", "--scenarios", "case_two", "--trials", "2",
               "--train-seeds", "1", "--test-seeds", "2", "--startup", "1", "--batch", "1", "--duration", "1.2",
               "--settle-from", "1.0", "--workers", "1", "--no-progress", "--out", str(out)])
    assert rc == outputs.EXIT_CODE
    kept = _one_clear_line(capsys, "tune", out / "heldout.json")
    assert "study.db with every trial told (the same command resumes it)" in kept
    for f in ("trials.json", "history.png", "tuned.yaml"):
        assert f in kept and (out / f).stat().st_size > 0
    assert not (out / "heldout.json").exists()
    _no_partials(out)


def test_bench_stops_at_a_full_disk_instead_of_recording_a_failed_measurement(tmp_path, monkeypatch, capsys):
    import adbsmc_ros.bench.measures as measures

    out = tmp_path / "bench"
    _full_at(monkeypatch, "bench.json")
    rc = main(["bench", "--what", "controller_steps", "--steps", "20", "--out", str(out)])
    assert rc == outputs.EXIT_CODE
    assert _one_clear_line(capsys, "bench", out / "bench.json") == "nothing (no output was complete yet)"

    def fills(*a, **k):  # a stage whose own writer meets the full disk
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out / "realtime" / "bridge.json"))

    monkeypatch.setattr(measures, "time_controller_steps", fills)
    rc = main(["bench", "--what", "controller_steps", "--steps", "20", "--out", str(out)])
    assert rc == outputs.EXIT_CODE
    _one_clear_line(capsys, "bench", out / "realtime" / "bridge.json")
    assert not glob.glob(str(out / "*.error.txt"))  # not a failed measurement: nothing more is written


def test_soak(tmp_path, monkeypatch, capsys):
    out = tmp_path / "soak"
    _full_at(monkeypatch, "soak.md")
    rc = main(["soak", "--realtime-minutes", "0", "--lockstep-minutes", "0", "--out", str(out)])  # no phase: writers only
    assert rc == outputs.EXIT_CODE
    assert _one_clear_line(capsys, "soak", out / "soak.md") == "soak.json"
    assert json.loads((out / "soak.json").read_text())["phases"] == []
    _no_partials(out)


# -- writers not ours, on a real full disk (root) --------------------------------------------------------

def _full_tmpfs(path, size="512k"):
    """Mount a tmpfs of ``size`` at ``path``; skip (with the reason) where this machine does not let us."""
    os.makedirs(path, exist_ok=True)
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True,
                           text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a small tmpfs here (mount failed: {exc}); needs root, as CI has")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here (mount refused: {r.stderr.strip()}); needs root, as CI has")


@pytest.fixture
def small_disk(tmp_path):
    disk = tmp_path / "disk"
    _full_tmpfs(disk)
    yield disk
    gc.collect()  # (a failed writer's file objects, held by the exception's frames, close when collected)
    r = subprocess.run(["umount", str(disk)], capture_output=True, text=True, timeout=60)
    if r.returncode != 0:  # a file the command left open on it: unmount lazily, and say so
        subprocess.run(["umount", "-l", str(disk)], capture_output=True, timeout=60)
        pytest.fail(f"the small disk stayed busy after the command (a file left open): {r.stderr.strip()}")


def test_render_on_a_full_disk(small_disk, tmp_path, capsys):
    probe = tmp_path / "probe.mp4"  # rendering must work here at all (EGL or OSMesa), else skip
    if main(["render", BAG, "--mp4", str(probe), "--fps", "4", "--width", "160", "--height", "160"]) != 0:
        pytest.skip("no headless OpenGL here: " + capsys.readouterr().err.strip()[-300:])
    capsys.readouterr()
    with open(small_disk / "filler", "wb", buffering=0) as fh:  # the disk full: not a byte left
        try:
            while True:
                fh.write(b"\0" * 4096)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    out = small_disk / "video.mp4"
    assert main(["render", BAG, "--mp4", str(out), "--fps", "4", "--width", "160", "--height", "160"]) == outputs.EXIT_CODE
    _one_clear_line(capsys, "render", out)
    assert not out.exists()
    _no_partials(small_disk)


def test_golden_record_on_a_full_disk_keeps_the_previous_bag(small_disk, tmp_path, monkeypatch, capsys):
    import adbsmc_ros.regression.golden as golden
    import adbsmc_ros.graph.run as run

    name = "adbsmc_joint_step"
    previous = small_disk / name
    previous.mkdir()
    (previous / "provenance.json").write_text('{"previous": true}\n')

    def recorded_run(controller, scenario, duration, timing, out, **kw):  # the golden set's own run, not a new graph
        shutil.copytree(BAG, os.path.join(out, "bag"))
        for f in ("metrics.json", "run.json"):
            shutil.copy(os.path.join(GOLDEN, name, f), os.path.join(out, f))
        return types.SimpleNamespace(info={"complete": True})

    monkeypatch.setattr(run, "run_graph", recorded_run)
    monkeypatch.setattr(golden.record, "__defaults__", (False, None, str(small_disk), print))  # root: the small disk
    # the bag (~690 kB) cannot fit the 512 kB disk: rosbags' writer meets ENOSPC
    assert main(["golden", "record", "--update", "--only", name]) == outputs.EXIT_CODE
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1 and NOSPACE in err, err
    assert f"cannot write {small_disk}/{name}.new" in err and err.rstrip().endswith(
        f"kept: the previous golden bag {name}, unchanged")
    assert (previous / "provenance.json").read_text() == '{"previous": true}\n'
    assert not (small_disk / f"{name}.new").exists()


def test_golden_record_writes_the_bag_through_the_same_writers_when_there_is_room(tmp_path, monkeypatch):
    """The success path of the writers ``golden record`` now goes through: staging, filtered bag,
    provenance.json, then the rename (the run itself: the golden set's own, as above)."""
    import adbsmc_ros.regression.golden as golden
    import adbsmc_ros.graph.run as run
    from adbsmc_ros.report.bags import read_run

    name = "adbsmc_joint_step"

    def recorded_run(controller, scenario, duration, timing, out, **kw):
        shutil.copytree(BAG, os.path.join(out, "bag"))
        for f in ("metrics.json", "run.json"):
            shutil.copy(os.path.join(GOLDEN, name, f), os.path.join(out, f))
        return types.SimpleNamespace(info={"complete": True})

    monkeypatch.setattr(run, "run_graph", recorded_run)
    assert golden.record(only=[name], root=str(tmp_path), log=lambda *a: None) == 0
    prov = json.loads((tmp_path / name / "provenance.json").read_text())
    assert prov["controller"] == "adbsmc" and prov["messages"]["/joint_states"] == round(golden.DURATION / 0.001)
    a, b = read_run(str(tmp_path / name / "bag"), "adbsmc", "joint_step"), read_run(BAG, "adbsmc", "joint_step")
    assert (a.q == b.q).all() and a.t.size == b.t.size  # the same messages, byte for byte
    assert not (tmp_path / f"{name}.new").exists()
    _no_partials(tmp_path)
