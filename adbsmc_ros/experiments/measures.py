"""Speed measurements behind ``adbsmc bench``: the machine's floor and ours, measured in one run.

An absolute time is not stable on shared 2-core machines, so every figure comes with the floor it is
judged against, measured in the same run, and the targets (issue 7, item 6) are ratios:

* ``floor.dynamics_us`` — Pinocchio ``crba`` + ``nonLinearEffects`` + ``computeGeneralizedGravity`` on
  the Panda (the model terms any model-based law needs), timed in blocks interleaved with the
  controllers' steps so that load hits both alike (:func:`time_controller_steps`);
* ``floor.echo_rtt_us``, ``floor.echo_on_time`` — a bare two-process rclpy ping-pong at 1 kHz with our
  messages, QoS and executor (:mod:`adbsmc_ros.experiments.echo`);
* ``controller_step_us.{name}`` — ``controller.step`` on the 7-DOF Panda over prescribed states near
  the reference (the law's own cost; nothing else in the timed call);
* ``offline_rtf.{panda,twolink}`` — simulated seconds per wall second of the offline runners'
  stepping loops (:func:`~adbsmc_ros.experiments.offline_panda.run_offline`, the paper's
  :func:`~adbsmc_ros.experiments.offline_two_dof.run_case`), set-up excluded; ``offline_setup_s`` —
  the set-up's wall seconds (config, model, plant, controller), apart;
* ``lockstep`` — cycles per wall second of the full ``adbsmc run`` graph and of bridge + test
  controller, from the bridge's summary;
* ``realtime`` — the full graph with ADBSMC at 1 kHz wall clock: success rate, misses, FCI errors,
  the bridge's own overruns, the command round trip, and the resident memory (``/proc/<pid>/status``
  VmRSS) of every node process after start-up and at the end.

Pure parts (percentiles, targets, the table, the record's schema) are functions of plain data and
unit-tested; the timing itself is never asserted by a test.
"""
from __future__ import annotations

import gc
import json
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from adbsmc_ros.core.controllers import CONTROLLERS

__all__ = [
    "percentiles_us", "time_controller_steps", "time_node_cycle", "offline_rtf", "echo_floor", "bridge_lockstep", "graph_lockstep",
    "graph_realtime", "rss_mb", "evaluate_targets", "format_table", "missing_keys", "REQUIRED_KEYS", "TARGETS",
]

CONTROLLER_NAMES = tuple(CONTROLLERS)

#: keys every bench record must hold (dotted paths; ``{name}`` expands to every controller and node)
REQUIRED_KEYS = (
    "floor.echo_rtt_us.p50", "floor.echo_rtt_us.p99", "floor.echo_on_time",
    "floor.dynamics_us.p50", "floor.dynamics_us.p99",
    *(f"controller_step_us.{c}.{k}" for c in CONTROLLER_NAMES for k in ("p50", "p99", "max")),
    "offline_rtf.panda", "offline_rtf.twolink", "offline_setup_s.panda", "offline_setup_s.twolink",
    "lockstep.graph_cycles_per_s", "lockstep.bridge_cycles_per_s",
    "realtime.duration_s", "realtime.success_rate", "realtime.missed", "realtime.max_consecutive_missed",
    "realtime.violations", "realtime.bridge_overruns",
    "realtime.rtt_us.p50", "realtime.rtt_us.p99", "realtime.rtt_us.max",
    *(f"realtime.rss_mb.{node}.{k}" for node in ("bridge", "controller", "injector", "recorder")
      for k in ("start", "end")),
    "targets",
)


# -- pure helpers ------------------------------------------------------------------------------------

def percentiles_us(samples, unit_s: float = 1.0) -> dict:
    """{p50, p99, max, count} in µs of ``samples`` given in units of ``unit_s`` seconds (1: seconds,
    1e-9: ns). Linear-interpolated percentiles (numpy's default); an empty sample gives Nones."""
    a = np.asarray(samples, dtype=float).reshape(-1)
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None, "count": 0}
    a = a * (unit_s * 1e6)
    p50, p99 = np.percentile(a, [50.0, 99.0])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max()), "count": int(a.size)}


def _get(record: Mapping, path: str):
    cur = record
    for part in path.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            return None
        cur = cur[part]
    return cur


def missing_keys(record: Mapping) -> list[str]:
    """The :data:`REQUIRED_KEYS` absent from ``record`` (a key whose value is None counts as present:
    it is reported as not measured, e.g. ``bridge_overruns`` of a bridge that does not count them)."""
    out = []
    for path in REQUIRED_KEYS:
        cur = record
        for part in path.split("."):
            if not isinstance(cur, Mapping) or part not in cur:
                out.append(path)
                break
            cur = cur[part]
    return out


#: name → (description, function(record) -> (value, bound) or None when an input is missing, comparison)
TARGETS: dict[str, tuple[str, Callable[[Mapping], tuple | None], str]] = {}


def _target(name: str, text: str, cmp: str):
    def deco(fn):
        TARGETS[name] = (text, fn, cmp)
        return fn
    return deco


def _both(*vals):
    return None if any(v is None for v in vals) else vals


@_target("adbsmc_step_p50", "ADBSMC step p50 <= 8 x floor.dynamics_us.p50", "<=")
def _t_p50(r):
    v = _both(_get(r, "controller_step_us.adbsmc.p50"), _get(r, "floor.dynamics_us.p50"))
    return v and (v[0], 8.0 * v[1])


@_target("adbsmc_step_p99", "ADBSMC step p99 <= 20 x floor.dynamics_us.p99", "<=")
def _t_p99(r):
    v = _both(_get(r, "controller_step_us.adbsmc.p99"), _get(r, "floor.dynamics_us.p99"))
    return v and (v[0], 20.0 * v[1])


@_target("graph_lockstep", "full-graph lockstep >= 0.6 x 1e6 / floor.echo_rtt_us.p50 cycles/s", ">=")
def _t_lockstep(r):
    v = _both(_get(r, "lockstep.graph_cycles_per_s"), _get(r, "floor.echo_rtt_us.p50"))
    return v and (v[0], 0.6 * 1e6 / v[1])


@_target("realtime_success", "realtime success rate >= floor.echo_on_time - 0.005", ">=")
def _t_success(r):
    v = _both(_get(r, "realtime.success_rate"), _get(r, "floor.echo_on_time"))
    return v and (v[0], v[1] - 0.005)


@_target("realtime_violations", "realtime FCI errors (communication_constraints_violation ...) == 0", "<=")
def _t_violations(r):
    v = _get(r, "realtime.violations")
    return None if v is None else (v, 0)


@_target("offline_panda", "offline Panda loop >= 20 x real time", ">=")
def _t_panda(r):
    v = _get(r, "offline_rtf.panda")
    return None if v is None else (v, 20.0)


@_target("offline_twolink", "offline 2-DOF loop >= 100 x real time", ">=")
def _t_twolink(r):
    v = _get(r, "offline_rtf.twolink")
    return None if v is None else (v, 100.0)


@_target("memory", "RSS growth of every node after start-up <= 1 MB", "<=")
def _t_memory(r):
    rss = _get(r, "realtime.rss_mb")
    if not isinstance(rss, Mapping) or not rss:
        return None
    growth = [v["end"] - v["start"] for v in rss.values()
              if isinstance(v, Mapping) and v.get("start") is not None and v.get("end") is not None]
    return (max(growth), 1.0) if growth else None


def evaluate_targets(record: Mapping) -> dict:
    """{name: {rule, value, bound, pass}} for every target of :data:`TARGETS`; ``pass`` is None (and
    value/bound None) when an input was not measured."""
    out = {}
    for name, (text, fn, cmp) in TARGETS.items():
        vb = fn(record)
        if not vb:
            out[name] = {"rule": text, "value": None, "bound": None, "pass": None}
            continue
        value, bound = float(vb[0]), float(vb[1])
        ok = value <= bound if cmp == "<=" else value >= bound
        out[name] = {"rule": text, "value": value, "bound": bound, "pass": bool(ok)}
    return out


def _f(v, digits=1) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if abs(v) != 0 and abs(v) < 0.1:
        return f"{v:.4f}"
    return f"{v:.{digits}f}"


def format_table(record: Mapping) -> str:
    """The bench table: what, measured, floor, ratio to the floor; then the targets with pass/fail."""
    fd = _get(record, "floor.dynamics_us.p50")
    fd99 = _get(record, "floor.dynamics_us.p99")
    fe = _get(record, "floor.echo_rtt_us.p50")
    rows = [("what", "ours", "floor", "ratio")]

    def ratio(a, b):
        return None if a is None or not b else a / b

    rows.append(("Pinocchio crba + nle + gravity (floor), p50 / p99 [µs]", "-",
                 f"{_f(fd, 2)} / {_f(fd99, 2)}", "1"))
    for name, st in (_get(record, "controller_step_us") or {}).items():
        rows.append((f"{name} step p50 / p99 / max [µs]", f"{_f(st['p50'])} / {_f(st['p99'])} / {_f(st['max'])}",
                     f"{_f(fd, 2)} / {_f(fd99, 2)}",
                     f"{_f(ratio(st['p50'], fd))}x / {_f(ratio(st['p99'], fd99))}x"))
    nc = _get(record, "node_cycle_us.adbsmc")
    if nc:
        rows.append(("controller node cycle, no middleware (ADBSMC) p50 / p99 [µs]",
                     f"{_f(nc['p50'])} / {_f(nc['p99'])}", f"{_f(fd, 2)} / {_f(fd99, 2)}",
                     f"{_f(ratio(nc['p50'], fd))}x / {_f(ratio(nc['p99'], fd99))}x"))
    rows.append(("echo ping-pong round trip p50 / p99 [µs] (floor)", "-",
                 f"{_f(fe)} / {_f(_get(record, 'floor.echo_rtt_us.p99'))}", "1"))
    st = _get(record, "floor.echo_single_threaded")
    if st:
        rows.append(("echo with SingleThreadedExecutor p50 / p99 [µs], on time", "-",
                     f"{_f(st['rtt_us']['p50'])} / {_f(st['rtt_us']['p99'])}, {_f(st['on_time'])}", ""))
    g = _get(record, "lockstep.graph_cycles_per_s")
    b = _get(record, "lockstep.bridge_cycles_per_s")
    echo_rate = None if not fe else 1e6 / fe
    rows.append(("lockstep full graph [cycles/s]", _f(g), f"{_f(echo_rate)} (1e6/echo p50)",
                 f"{_f(ratio(g, echo_rate), 2)}x"))
    rows.append(("lockstep bridge + test controller [cycles/s]", _f(b), f"{_f(echo_rate)} (1e6/echo p50)",
                 f"{_f(ratio(b, echo_rate), 2)}x"))
    rt = _get(record, "realtime") or {}
    rows.append((f"realtime full graph, {_f(rt.get('duration_s'))} s: success rate", _f(rt.get("success_rate")),
                 f"{_f(_get(record, 'floor.echo_on_time'))} (echo on time)", ""))
    rows.append(("realtime: missed / max consecutive / FCI errors / bridge overruns",
                 f"{rt.get('missed')} / {rt.get('max_consecutive_missed')} / {rt.get('violations')} / "
                 f"{rt.get('bridge_overruns', '-')}", "", ""))
    rtt = rt.get("rtt_us") or {}
    rows.append(("realtime round trip p50 / p99 / max [µs]",
                 f"{_f(rtt.get('p50'))} / {_f(rtt.get('p99'))} / {_f(rtt.get('max'))}",
                 f"{_f(fe)} / {_f(_get(record, 'floor.echo_rtt_us.p99'))}", f"{_f(ratio(rtt.get('p50'), fe))}x"))
    for node, v in (rt.get("rss_mb") or {}).items():
        rows.append((f"RSS {node} start -> end [MB]", f"{_f(v.get('start'))} -> {_f(v.get('end'))}", "", ""))
    for key, label in (("panda", "offline Panda"), ("twolink", "offline 2-DOF")):
        rows.append((f"{label}: loop [x real time] / set-up [s]",
                     f"{_f(_get(record, f'offline_rtf.{key}'))} / {_f(_get(record, f'offline_setup_s.{key}'), 2)}",
                     "", ""))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append("")
    lines.append("targets (issue 7, ratios to the floor measured in this run):")
    for name, t in (record.get("targets") or {}).items():
        verdict = {True: "PASS", False: "FAIL", None: "n/a "}[t["pass"]]
        lines.append(f"  {verdict}  {name:<20} {_f(t['value'], 3):>10} vs {_f(t['bound'], 3):>10}   {t['rule']}")
    return "\n".join(lines)


# -- in-process measurements ---------------------------------------------------------------------------

def time_controller_steps(n_steps: int = 20000, names: Sequence[str] = CONTROLLER_NAMES, blocks: int = 20,
                          progress: Callable[[str], None] | None = None) -> dict:
    """Wall time [s] of each ``controller.step`` on the Panda (config/panda.yaml, commands without G)
    and of the floor (crba + nle + gravity), ``n_steps`` each, in ``blocks`` interleaved blocks.

    States: q = q_d + 2 mrad·sin(…), q̇ = q̇_d + 0.05 rad/s·cos(…) along the reference (deterministic);
    after each step the command is reported as applied (``set_applied_torque``, outside the timing),
    as the node does. Returns {"floor": samples, name: samples}.
    """
    import pinocchio as pin

    from adbsmc_ros.core.models import PinocchioModel
    from adbsmc_ros.core.config import load_panda_setup

    setup = load_panda_setup()
    model = PinocchioModel()
    n = model.n
    per_block = max(1, n_steps // blocks)
    total = per_block * blocks
    dt = setup.control_dt
    idx = np.arange(n)
    refs, qs, dqs = [], [], []
    for k in range(total):
        t = k * dt
        r = setup.reference(t)
        refs.append(r)
        qs.append(r.q_d + 2e-3 * np.sin(3.0 * t + idx))
        dqs.append(r.dq_d + 0.05 * np.cos(2.0 * t + 2.0 * idx))
    ctrls = {name: setup.make_controller(name, model) for name in names}
    for c in ctrls.values():
        c.reset(0.0, qs[0], dqs[0])
    out = {"floor": np.empty(total), **{name: np.empty(total) for name in names}}
    pm, pd = model.model, model.data
    crba, nle, grav = pin.crba, pin.nonLinearEffects, pin.computeGeneralizedGravity
    pc = time.perf_counter
    gc.collect()
    gc.freeze()
    for b in range(blocks):
        lo = b * per_block
        fl = out["floor"]
        for k in range(lo, lo + per_block):
            q, dq = qs[k], dqs[k]
            t0 = pc()
            crba(pm, pd, q)
            nle(pm, pd, q, dq)
            grav(pm, pd, q)
            fl[k] = pc() - t0
        for name, c in ctrls.items():
            step, apply, samples = c.step, c.set_applied_torque, out[name]
            for k in range(lo, lo + per_block):
                t, q, dq, r = k * dt, qs[k], dqs[k], refs[k]
                t0 = pc()
                tau, _ = step(t, q, dq, r)
                samples[k] = pc() - t0
                apply(tau)
        if progress is not None:
            progress(f"controller steps: block {b + 1}/{blocks}")
    gc.unfreeze()
    return out


def time_node_cycle(n_steps: int = 10000, name: str = "adbsmc") -> np.ndarray:
    """Wall time [s] of the controller node's cycle without the middleware:
    :meth:`~adbsmc_ros.core.control_loop.ControlLoop.answer` (name mapping of a JointState-like
    state with array.array fields, checks, reference, law + observer, smooth start, applied torque,
    internals) on the Panda, ``n_steps`` consecutive states along the reference."""
    import array

    from adbsmc_ros.core.models import PinocchioModel
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.control_loop import ControlLoop

    setup = load_panda_setup()
    ctrl = setup.make_controller(name, PinocchioModel())
    loop = ControlLoop(ctrl, setup.reference, list(setup.joint_names), setup.control_dt, 900.0, 0.0)
    dt_ns = int(round(setup.control_dt * 1e9))
    idx = np.arange(ctrl.n)
    states = []
    for k in range(n_steps):
        r = setup.reference(k * setup.control_dt)
        states.append((list(setup.joint_names), k * dt_ns, array.array("d", r.q_d + 2e-3 * np.sin(3e-3 * k + idx)),
                       array.array("d", r.dq_d)))
    out = np.empty(n_steps)
    pc = time.perf_counter
    answer = loop.answer
    gc.collect()
    gc.freeze()
    for k, (names, t_ns, pos, vel) in enumerate(states):
        t0 = pc()
        answer(names, t_ns, pos, vel)
        out[k] = pc() - t0
    gc.unfreeze()
    return out


def offline_rtf(which: str, duration: float | None = None) -> dict:
    """One offline run of ADBSMC — ``panda`` (the impact scenario, 8 s) or ``twolink`` (the paper's Case
    One, 20 s) — timed in two parts: ``setup_s`` (config, model, plant, controller: everything before
    the first step) and ``loop_s`` (the stepping loop); ``rtf`` = simulated s per wall s of the loop."""
    t0 = time.perf_counter()
    if which == "panda":
        from .offline_panda import run_offline

        T = 8.0 if duration is None else float(duration)
        info = run_offline("adbsmc", "impact", duration=T).info
        setup_s = info["setup_s"]
    elif which == "twolink":
        from adbsmc_ros.experiments.offline_two_dof import load_paper_config, run_case

        T = 20.0 if duration is None else float(duration)
        exp, gains = load_paper_config()
        t1 = time.perf_counter()
        info = run_case("adbsmc", "case_one", exp, gains, duration=T).info
        setup_s = (t1 - t0) + info["setup_s"]  # the paper's config file is part of the set-up
    else:
        raise ValueError(f"offline_rtf: unknown runner {which!r} (panda, twolink)")
    wall = time.perf_counter() - t0
    return {"sim_s": T, "wall_s": wall, "setup_s": setup_s, "loop_s": info["loop_s"], "rtf": T / info["loop_s"]}


# -- graphs ------------------------------------------------------------------------------------------

def rss_mb(pid: int) -> float | None:
    """Resident set size [MB = 2^20 bytes] of a process from ``/proc/<pid>/status`` (None if gone)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def echo_floor(seconds: float, workdir: str, log: Callable[[str], None] | None = None,
               executor: str = "events") -> dict:
    """The two-process ping-pong (:mod:`adbsmc_ros.experiments.echo`) on a private domain, with our
    nodes' EventsExecutor (``executor="single"``: SingleThreadedExecutor, for comparison)."""
    from .graph import Graph

    out = os.path.join(os.path.abspath(workdir), f"echo_{executor}.json")
    with Graph(log_dir=os.path.join(workdir, "logs")) as g:
        g.start_node("pong", "adbsmc_ros.experiments.echo", args=["pong", "--executor", executor], expect_exit=False)
        g.wait_for_output("pong", r"pong: ready", timeout=60)
        g.start_node("ping", "adbsmc_ros.experiments.echo", args=["ping", "--seconds", str(seconds), "--out", out,
                                                                  "--executor", executor])
        deadline = time.monotonic() + 90.0 + 3.0 * seconds
        last = ""
        while True:
            try:
                g.wait("ping", timeout=1.0)
                break
            except Exception as exc:
                if type(exc).__name__ == "NodeFailed" or time.monotonic() > deadline:
                    raise
            found = re.findall(r"ping: (\d+) / (\d+)", g.nodes["ping"].output()[-500:])
            if log and found and found[-1] != last:
                last = found[-1]
                log(f"echo floor: {last[0]} / {last[1]} round trips")
        g.stop("pong")
    with open(out, encoding="utf-8") as fh:
        e = json.load(fh)
    return {"rtt_us": percentiles_us(e["rtt_ns"], 1e-9), "on_time": e["on_time"], "pings": e["pings"],
            "lost": e["lost"]}


def bridge_lockstep(seconds: float, workdir: str) -> dict:
    """Bridge + the controller node running the lightest law (joint impedance) in lockstep: the bridge's
    summary (the two-process loop without injector and recorder)."""
    from .graph import Graph

    summary_path = os.path.join(os.path.abspath(workdir), "bridge.json")
    with Graph(log_dir=os.path.join(workdir, "logs")) as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", params={
            "timing": "lockstep", "duration": seconds, "summary_path": summary_path, "start_timeout": 60.0})
        g.start_node("controller", "adbsmc_ros.nodes.controller_node", expect_exit=False,
                     params={"use_sim_time": True, "controller": "impedance"})
        g.wait("bridge", timeout=120.0 + 20.0 * seconds)
        g.stop("controller")
    with open(summary_path, encoding="utf-8") as fh:
        return json.load(fh)


_SIM_RX = re.compile(r"progress: sim time ([0-9.]+) s")


class _RssMonitor:
    """Samples VmRSS of every node of the graph: ``start`` once the controller has answered its first
    state and ``settle`` [s wall] more have passed (start-up done: model built, first allocations of the
    1 kHz path made), ``end`` from the last sample of each live process, and the maximum in between."""

    def __init__(self, settle: float = 2.0, log=None):
        self.settle = float(settle)
        self.rss: dict[str, dict] = {}
        self.started = False
        self._first_answer = None
        self.log = log

    def _sample(self, graph) -> dict:
        return {name: rss_mb(node.pid) for name, node in graph.nodes.items()}

    def __call__(self, graph, when: str) -> None:
        if not self.started:
            if when != "poll" or "controller" not in graph.nodes:
                return
            if self._first_answer is None:
                if "first state answered" in graph.nodes["controller"].output()[-20000:]:
                    self._first_answer = time.monotonic()
                return
            if time.monotonic() - self._first_answer < self.settle:
                return
            self.started = True
            sample = self._sample(graph)
            self.rss = {name: {"start": v, "end": v, "max": v} for name, v in sample.items()}
            if self.log:
                self.log("RSS after start-up [MB]: " + ", ".join(f"{k} {v:.1f}" for k, v in sample.items() if v))
            return
        # the latest sample of a live process is its "end" (the bridge has exited by the "end" call)
        for name, v in self._sample(graph).items():
            r = self.rss.setdefault(name, {"start": None, "end": None, "max": None})
            if v is not None:
                r["end"] = v
                r["max"] = v if r["max"] is None else max(r["max"], v)


def graph_lockstep(seconds: float, workdir: str, log=None) -> dict:
    """The full ``adbsmc run`` graph (bridge, ADBSMC, injector, recorder) in lockstep, impact scenario."""
    from .run import run_graph

    res = run_graph("adbsmc", "impact", seconds, "lockstep", workdir, log=log, plots_on=False)
    return res.info


#: s of realtime bridge time added for the controller's start-up (it answers from its first state on;
#: the statistics count from the first command, see :func:`realtime_record`)
REALTIME_STARTUP = 10.0


def graph_realtime(seconds: float, workdir: str, log=None) -> dict:
    """The full graph with ADBSMC in realtime (1 kHz wall clock): the bridge runs ``seconds`` +
    :data:`REALTIME_STARTUP`; the bridge's summary plus the RSS of every node."""
    from .run import run_graph

    mon = _RssMonitor(log=log)
    res = run_graph("adbsmc", "impact", seconds + REALTIME_STARTUP, "realtime", workdir, log=log, plots_on=False,
                    monitor=mon)
    with open(os.path.join(workdir, "bridge.json"), encoding="utf-8") as fh:
        summary = json.load(fh)
    return {"summary": summary, "rss_mb": mon.rss, "info": res.info}


def _first(d: Mapping, *paths, default=None):
    for p in paths:
        v = _get(d, p)
        if v is not None:
            return v
    return default


def realtime_record(rt: Mapping, seconds: float) -> dict:
    """The ``realtime`` block of the record from :func:`graph_realtime`'s result (tolerant of the
    bridge summary's layout: ``bridge_overruns`` is None when the bridge does not report it)."""
    s = rt["summary"]
    dt = float(s.get("control_dt") or 0.001)
    cycles = _first(s, "cycles_since_first_command")
    errors = s.get("error_events") or []
    lat = s.get("latency") or {}
    return {
        "duration_s": cycles * dt if cycles else float(seconds),
        "success_rate": _first(s, "commands_in_time_fraction"),
        "missed": _first(s, "fci.lost", "missed"),
        "max_consecutive_missed": _first(s, "max_consecutive_misses"),
        "violations": len(errors),
        "violation_names": sorted({e.get("error", "?") for e in errors}),
        "bridge_overruns": _first(s, "bridge_overruns", "realtime.bridge_overruns"),
        "bridge_overruns_reported": _first(s, "bridge_overruns", "realtime.bridge_overruns") is not None,
        "late_commands": _first(s, "realtime.late_commands"),
        "rtt_us": {"p50": lat.get("p50_us"), "p99": lat.get("p99_us"), "max": lat.get("max_us")},
        "rss_mb": {k: {"start": v.get("start"), "end": v.get("end"), "max": v.get("max")}
                   for k, v in rt["rss_mb"].items()},
    }
