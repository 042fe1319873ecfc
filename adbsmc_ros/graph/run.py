"""``adbsmc run``: the closed loop over ROS 2 — bridge, controller, injector and recorder as processes.

::

    adbsmc run [--controller adbsmc] [--scenario impact] [--timing lockstep|realtime] [--duration S]
               [--config FILE] [--params-file FILE] [--out DIR] [--video] [--foxglove] [--no-plots]

Starts the nodes of :func:`adbsmc_ros.graph.description.sim_graph` (the launch file's description too) on a
private domain (:class:`~adbsmc_ros.graph.supervisor.Graph`), shows the sim-time progress, stops them
cleanly (the recorder drains and closes the bag) and writes the bag, run.json, the bridge's summary,
metrics, table, plots and report.html into ``DIR``. Promises: in lockstep the trajectory equals
:func:`~adbsmc_ros.offline.panda.run_offline`'s; a node that fails mid-run stops the run,
flagged incomplete with the reason; a ``/**`` typo stops it before anything starts. docs/commands.md.
"""
from __future__ import annotations

import json
import logging
import os
import re
import shutil
import sys
import time

from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.graph.description import EXECUTABLES, SIM_PRE_TOPICS, sim_graph

from adbsmc_ros.report import outputs

__all__ = ["command", "run_graph", "NODE_MODULES"]

#: key -> python module of each node (from the one graph description the launch files use too)
NODE_MODULES = {key: module for key, (_exe, module, _name) in EXECUTABLES.items()}
_PROGRESS_RX = re.compile(r"progress: sim time ([0-9.]+) s")


def _progress(graph, duration: float, t_start: float, log, last: list) -> None:
    text = graph.nodes["recorder"].output()
    found = _PROGRESS_RX.findall(text[-4000:])
    if found and found[-1] != last[0]:
        last[0] = found[-1]
        t = float(found[-1])
        log(f"  sim time {t:6.2f} / {duration:g} s  ({100.0 * t / duration:5.1f} %), wall {time.monotonic() - t_start:5.1f} s")


def _last_error(tail: str) -> str:
    """The node's own last error line from its log tail (``<node>: error: …`` / ``invalid parameter``), or ''."""
    for line in reversed(tail.splitlines()):
        if ": error: " in line or "invalid parameter" in line or "Error" in line:
            return line.strip()[:300]
    return ""


def _bag_note(result, dt: float) -> str:
    """What the bag holds, for the messages: "the bag up to step K (t = X s, N samples)[, readable as an unclosed bag]"."""
    if not result.t.size:
        return "the bag, with no complete sample"
    t_end = float(result.t[-1])
    text = f"the bag up to step {int(round(t_end / dt))} (t = {t_end:.3f} s, {result.t.size} samples)"
    return text + (", readable as an unclosed bag" if result.info.get("bag_unclosed") else "")


def run_graph(controller: str, scenario: str, duration: float | None, timing: str, out: str, config: str | None = None,
              log=print, timeout: float | None = None, plots_on: bool = True, settle_from: float | None = None,
              bridge_params: dict | None = None, monitor=None, controller_params: dict | None = None,
              video: bool = False, foxglove_port: int | None = None, params_file: str | None = None,
              bag_path: str | None = None):
    """Run the ROS graph once; write the outputs into ``out``; return the RunResult read from the bag.

    ``monitor(graph, when)``, if given, is called once every node has been started (``when`` =
    "started"), while the bridge runs ("poll", about every 0.5 s) and once before the nodes are
    stopped ("end"); ``adbsmc bench`` samples memory and CPU with it. ``controller_params`` are added
    to the controller's (``bridge_params`` to the bridge's), e.g. ``rt_priority``.

    ``video`` renders ``out/video.mp4`` (:mod:`~adbsmc_ros.report.render`); ``foxglove_port`` starts
    the Foxglove relay node (:mod:`~adbsmc_ros.nodes.foxglove_relay`) on 127.0.0.1 beside the graph. With
    ``plots_on`` the report page ``out/report.html`` is written (:mod:`~adbsmc_ros.report.html`).

    ``bag_path``: where the recorder writes the bag (default ``out/bag``; must not exist). A node that fails
    mid-run (crashes, is killed, the recorder's disk fills) stops the run: the others are stopped cleanly,
    what the bag holds is read (a bag never closed too), and the run is flagged incomplete with the reason
    (``info["problems"]``, run.json); docs/safety.md, "Faults".

    ``params_file``: a graph-wide ROS 2 parameter file for every node (node-named sections and ``/**``; the
    run's own parameters win over it); a ``/**`` key no node declares stops the run before anything starts.

    ``log`` receives progress lines (``None``: quiet). Raises :class:`ParameterError` before starting
    anything when an argument is invalid, :class:`~adbsmc_ros.graph.supervisor.NodeFailed` when a
    node fails.
    """
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.params import config_path
    from adbsmc_ros.core.scenarios import load_scenario
    from adbsmc_ros.graph.supervisor import Graph
    from adbsmc_ros.report.html import run_provenance

    log = log or (lambda *a, **k: None)
    _check(controller, scenario, timing)
    setup = load_panda_setup(config)
    scen = load_scenario(scenario)
    T = scen.duration if duration is None else float(duration)
    if not T > 0:
        raise ParameterError(f"duration must be > 0, got {T}")
    settle = scen.settle_from if settle_from is None else float(settle_from)
    if not T > settle:
        settle = 0.0
    out = os.path.abspath(out)
    bag = _fresh_bag(out, bag_path)
    outputs.makedirs(out)
    cfg = os.path.abspath(config_path(config)) if config else ""  # "fr3" → config/fr3.yaml
    injector_params = {}
    if setup.robot is not None and setup.robot.name == "fr3":  # the MuJoCo FR3 (no hand: impacts on the flange)
        bridge_params = {"robot": "fr3", **(bridge_params or {})}
        if getattr(scen.params, "impact_body", None) == "panda_hand":
            injector_params["impact_body"] = "fr3_link8"
    meta = {"controller": controller, "scenario": scenario, "duration": T, "timing": timing, "config": cfg,
            "control_dt": setup.control_dt, "settle_from": settle}
    meta.update(run_provenance(setup, scen, controller))  # the report page's provenance (issue 17)
    # flagged incomplete until the run is judged (a process killed, a disk full: this version stays, true)
    outputs.write_json(os.path.join(out, "run.json"), {**meta, "complete": False, "problems": [
        "the run did not finish: this run.json was written at its start"]}, "run.json (the run's settings, "
        "flagged incomplete)", indent=1)
    q0 = [float(v) for v in setup.reference(0.0).q_d]
    timeout = timeout or (120.0 + 30.0 * T)
    t_start = time.monotonic()
    log(f"adbsmc run: {controller} on {scenario}, {T:g} s, {timing}; output {out}")
    specs = {spec.key: spec for spec in sim_graph(
        controller, scenario, T, timing, setup.control_dt, q0, setup.joint_names, bag,
        summary_path=os.path.join(out, "bridge.json"), config=cfg, bridge_params=bridge_params,
        injector_params=injector_params, controller_params=controller_params, params_file=params_file or "")}
    if foxglove_port is not None:  # the relay subscribes to the controller's topics too: wait for it and the recorder
        specs["controller"].parameters["wait_for_subscribers"] += 1
    with Graph(log_dir=os.path.join(out, "logs")) as g:
        _start_in_order(g, specs, foxglove_port, monitor, log)
        failed = _wait_for_the_bridge(g, T, t_start, timeout, monitor, log)
        if monitor is not None:
            monitor(g, "end")
        problems = _stop_in_order(g, failed, foxglove_port, log)
    wall = time.monotonic() - t_start
    result, settle = _read_and_check(out, bag, meta, problems, wall, controller, scenario, setup.control_dt, T, timing,
                                     settle, log)
    _write_run_outputs(result, out, bag, settle, plots_on, video, log)
    if problems:
        log(f"  WARNING: this run is incomplete ({'; '.join(problems)}): its metrics are flagged in run.json")
    return result


def _check(controller: str, scenario: str, timing: str) -> None:
    """ParameterError for an unknown controller, scenario or timing, before anything starts."""
    from adbsmc_ros.core.controllers import CONTROLLERS
    from adbsmc_ros.core.scenarios import SCENARIOS

    if controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {controller!r}; allowed: {', '.join(CONTROLLERS)}")
    if scenario not in SCENARIOS:
        raise ParameterError(f"unknown scenario {scenario!r}; allowed: {', '.join(SCENARIOS)}")
    if timing not in ("lockstep", "realtime"):
        raise ParameterError(f"timing must be lockstep or realtime, got {timing!r}")


def _fresh_bag(out: str, bag_path: str | None) -> str:
    """Where the recorder writes: ``bag_path`` (elsewhere, another disk: must not exist, never removed, as the
    recorder never overwrites a bag) or ``out/bag`` (an old one removed)."""
    if bag_path:
        bag = os.path.abspath(bag_path)
        if os.path.exists(bag):
            raise ParameterError(f"bag path {bag!r} exists; a bag is never overwritten")
        return bag
    bag = os.path.join(out, "bag")
    if os.path.exists(bag):
        shutil.rmtree(bag)
    return bag


def _start_in_order(g, specs: dict, foxglove_port: int | None, monitor, log) -> None:
    """Recorder, bridge and injector together (their imports and discovery overlap): the recorder having
    matched every publisher of the bridge and the injector is the readiness that counts (the bridge
    publishes no state before the controller's command publisher matches it); then the controller."""
    def start(key):
        spec = specs[key]
        extra = {"params_file": spec.params_files[0], "node_name": spec.name} if spec.params_files else {}
        g.start_node(key, spec.module, params=spec.parameters, remap=dict(spec.remappings) or None,
                     expect_exit=spec.expect_exit, **extra)

    start("recorder")
    start("bridge")
    start("injector")
    g.wait_for_output("recorder", r"ready: recording", timeout=60)
    for topic in SIM_PRE_TOPICS:
        g.wait_for_output("recorder", f"publisher matched on {re.escape(topic)}\n", timeout=60)
    if foxglove_port is not None:  # the live view: a relay to the Foxglove WebSocket protocol (issue 17)
        g.start_node("foxglove", "adbsmc_ros.nodes.foxglove_relay", args=["--port", str(int(foxglove_port))],
                     expect_exit=False)
        log("  " + g.wait_for_output("foxglove", r"ready: foxglove relay on ws://[0-9.:]+", timeout=60).group(0))
    start("controller")
    if monitor is not None:
        monitor(g, "started")
    log("  graph up: recorder, bridge, injector, controller (logs in "
        f"{os.path.relpath(g.log_dir)}); waiting for the bridge")


def _wait_for_the_bridge(g, T: float, t_start: float, timeout: float, monitor, log):
    """Poll until the bridge exits (its run done); return the NodeFailed of a node that crashed or was
    killed mid-run (any node: the run stops there, flagged: docs/safety.md, "Faults"), else None."""
    from adbsmc_ros.graph.supervisor import GraphError, NodeFailed

    last = [None]
    deadline = time.monotonic() + timeout
    while True:
        try:
            g.wait("bridge", timeout=0.5)
            return None
        except NodeFailed as exc:
            return exc
        except GraphError:  # the short timeout: keep polling
            if time.monotonic() > deadline:
                raise
        _progress(g, T, t_start, log, last)
        if monitor is not None:
            monitor(g, "poll")


def _stop_in_order(g, failed, foxglove_port: int | None, log) -> list[str]:
    """Stop the graph, the recorder first; return the problems seen (a node failed, the recorder's exit)."""
    problems = []
    if failed is not None:
        why = _last_error(failed.tail)
        problems.append(f"{failed.name} exited with {failed.returncode} mid-run{': ' + why if why else ''} "
                        f"(log {failed.log_path})")
        log(f"  {failed.name} failed (exit code {failed.returncode}): stopping the run; {problems[-1]}")
        g.forget_failure(failed.name)
        g.stop("bridge")  # first: the source of the steps (its summary is written), so the run's topics go quiet
    # the bridge is done (or the run stopped), so nothing new is published: stop the recorder first, while
    # the other publishers are alive (a reliable writer that exits takes its unsent samples with it); on a
    # loaded machine it may be seconds behind: it drains until the run's topics are quiet (the bridge's,
    # whose publisher is gone, at once; the controller's and injector's after drain_quiet, one DDS
    # heartbeat period: what they still have for it is announced within one), ignoring /diagnostics
    rc = g.stop("recorder", timeout=45.0)
    if rc != 0 and (failed is None or failed.name != "recorder"):
        why = _last_error(g.nodes["recorder"].tail())
        problems.append(f"bag_recorder exited with {rc}{': ' + why if why else ''} (log {g.nodes['recorder'].log_path})")
    for key in ("bridge", "controller", "injector"):  # (the bridge only if the run stopped early)
        g.stop(key)
    if foxglove_port is not None:
        g.stop("foxglove")
    return problems


def _read_and_check(out, bag, meta, problems, wall, controller, scenario, control_dt, T, timing, settle, log):
    """The bag read back and the run's integrity judged (problems appended; run.json rewritten with the
    verdict); returns (the RunResult, the settled window's start)."""
    from adbsmc_ros.graph.supervisor import GraphError
    from adbsmc_ros.report.bags import BagError, read_run

    summary = {}
    try:
        with open(os.path.join(out, "bridge.json"), encoding="utf-8") as fh:
            summary = json.load(fh)
        outputs.kept(os.path.join(out, "bridge.json"))
    except (OSError, ValueError):
        problems.append("the bridge wrote no summary (bridge.json): it was killed or could not write it")
    reader_log = logging.getLogger(BagError.__module__)  # its "never closed" warning: a problem below instead
    level = reader_log.level
    reader_log.setLevel(logging.ERROR)
    try:
        result = read_run(bag, controller, scenario, control_dt=control_dt)
    except BagError as exc:
        problems.append(f"the bag cannot be read: {exc}")
        meta.update({"wall_s": wall, "samples": 0, "complete": False, "problems": problems})
        log("  the run failed: " + "; ".join(problems))
        outputs.write_json(os.path.join(out, "run.json"), meta, indent=1, keep_previous=True)
        raise GraphError("adbsmc run failed: " + "; ".join(problems)) from None
    finally:
        reader_log.setLevel(level)
    outputs.kept(bag, _bag_note(result, control_dt))
    if result.t.size and settle > 0.0 and not result.t[-1] > settle:  # a run stopped early: metrics over all of it
        log(f"  the run ends at {result.t[-1]:.3f} s, before settle_from = {settle:g} s: metrics from t = 0")
        settle = 0.0
        meta["settle_from"] = settle  # run.json: the window its metrics used (adbsmc report BAG reads it)
    if result.info.get("bag_unclosed"):
        problems.append(f"the bag was never closed: read {result.info['bag_unclosed']['messages']} messages from its "
                        "complete chunks")
    result.info.update({"timing": timing, "wall_s": wall, "bridge": {k: summary.get(k) for k in (
        "steps", "states_published", "state_republishes", "commands_used", "commands_stale", "misses_timeout",
        "steps_per_second", "robot_mode", "current_errors", "latency", "control_command_success_rate",
        "disturbance_timeouts")}})
    n_steps = int(round(T / control_dt))
    if summary and int(summary["steps"]) < n_steps:
        problems.append(f"the bridge ran {summary['steps']} of {n_steps} steps")
    # Integrity: every step must be in the bag, and in lockstep no step may have run on a timeout (a
    # timed-out step reuses the last torque or disturbance: the run no longer equals the offline one).
    if summary and int(result.t.size) != int(summary["steps"]):
        problems.append(f"the bag holds {result.t.size} aligned samples for {summary['steps']} steps")
    if timing == "lockstep":
        for key in ("misses_timeout", "disturbance_timeouts"):
            if summary.get(key):
                problems.append(f"{key} = {summary[key]}")
    result.info["complete"] = not problems
    result.info["problems"] = problems
    meta.update({"wall_s": wall, "samples": int(result.t.size), "complete": not problems, "problems": problems})
    if summary:
        log(f"  {'done' if int(summary['steps']) >= n_steps else 'stopped'}: {summary.get('steps')} steps, "
            f"{summary.get('steps_per_second') or 0:.0f} steps/s, mode {summary.get('robot_mode')}, errors "
            f"{summary.get('current_errors')}, misses {summary.get('misses_timeout')}; wall {wall:.1f} s")
    else:  # what is known without the bridge's summary: the bag
        log(f"  stopped: no bridge summary; {_bag_note(result, control_dt)}; wall {wall:.1f} s")
    if problems:  # before the outputs are written (a full disk may stop them): the reasons are seen
        log(f"  incomplete: {'; '.join(problems)}")
    outputs.write_json(os.path.join(out, "run.json"), meta, indent=1, keep_previous=True)
    return result, settle


def _write_run_outputs(result, out: str, bag: str, settle: float, plots_on: bool, video: bool, log) -> None:
    """metrics.json, plots and the table; the video; the report page."""
    from adbsmc_ros.report.summary import write_outputs

    write_outputs(result, out, settle, None, plots_on=plots_on, log=log)
    if video:
        from adbsmc_ros.report.render import render_video

        render_video(bag, os.path.join(out, "video.mp4"), result=result, log=log)
    if plots_on:
        from adbsmc_ros.report.html import load_run_view, write_html

        write_html([load_run_view(bag, settle_from=settle, result=result)], os.path.join(out, "report.html"), log=log)


def command(args) -> int:
    from adbsmc_ros.graph.supervisor import GraphError

    try:
        result = run_graph(args.controller, args.scenario, args.duration, args.timing, args.out, args.config,
                           plots_on=not args.no_plots, video=args.video,
                           foxglove_port=args.foxglove_port if args.foxglove else None,
                           params_file=args.params_file)
    except GraphError as exc:
        print(f"adbsmc run: {exc}", file=sys.stderr)
        return 1
    return 0 if result.info.get("complete", True) else 1
