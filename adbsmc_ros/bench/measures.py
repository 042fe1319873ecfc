"""What ``adbsmc bench`` times, and its targets: every figure beside the floor it is judged against,
measured in the same run (absolute times on shared 2-core machines are not stable; ratios compare).

Floors: ``floor.dynamics_us`` (Pinocchio crba + nle + gravity, interleaved with the controllers'
steps), ``floor.echo_*`` (a bare two-process rclpy ping-pong, :mod:`~adbsmc_ros.bench.echo`),
``floor.wakeup_latency_us`` (a SCHED_FIFO 1 kHz sleeper). Ours: ``controller_step_us``,
``node_cycle_us``, ``offline_rtf`` / ``offline_setup_s``, ``lockstep`` and ``realtime`` (rates, CPU and
wake-ups per step per node, success, violations, memory), ``fci_peer``, ``make_run``, ``profile``.
:data:`TARGETS` and :func:`evaluate_targets` judge a record; the pure parts (percentiles, targets, the
table, the record's schema) are unit-tested on constructed records; no test asserts a timing.
Every key and target: docs/speed.md.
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
#: the four node processes of the ``adbsmc run`` graph (run_graph's keys)
GRAPH_NODES = ("bridge", "controller", "injector", "recorder")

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
    # issue 15: the accounting, the machine's wake-up latency, the hardware path, `make run`
    "floor.echo_cpu_us_per_round_trip", "floor.wakeup_latency_us.p99", "floor.wakeup_latency_us.max",
    "floor.stalls_over_20ms",
    *(f"{run}.cpu_us_per_step.{node}" for run in ("lockstep", "realtime")
      for node in ("bridge", "controller", "injector", "recorder", "total")),
    "realtime.scheduling",
    "fci_peer.answered_in_cycle", "fci_peer.success_rate", "fci_peer.lost", "fci_peer.violations",
    "fci_peer.rtt_us.p50", "fci_peer.rtt_us.p99", "fci_peer.rtt_us.max", "fci_peer.server_pace",
    "make_run.wall_s",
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


@_target("adbsmc_step_p50", "ADBSMC step p50 <= 4 x floor.dynamics_us.p50", "<=")
def _t_p50(r):
    v = _both(_get(r, "controller_step_us.adbsmc.p50"), _get(r, "floor.dynamics_us.p50"))
    return v and (v[0], 4.0 * v[1])


@_target("adbsmc_step_p99", "ADBSMC step p99 <= 10 x floor.dynamics_us.p99", "<=")
def _t_p99(r):
    v = _both(_get(r, "controller_step_us.adbsmc.p99"), _get(r, "floor.dynamics_us.p99"))
    return v and (v[0], 10.0 * v[1])


@_target("node_cycle_p50", "controller node cycle (no middleware) p50 <= 8 x floor.dynamics_us.p50", "<=")
def _t_node_cycle(r):
    v = _both(_get(r, "node_cycle_us.adbsmc.p50"), _get(r, "floor.dynamics_us.p50"))
    return v and (v[0], 8.0 * v[1])


@_target("cpu_per_step", "lockstep.cpu_us_per_step.total <= 2 x floor.echo_cpu_us_per_round_trip", "<=")
def _t_cpu(r):
    v = _both(_get(r, "lockstep.cpu_us_per_step.total"), _get(r, "floor.echo_cpu_us_per_round_trip"))
    return v and (v[0], 2.0 * v[1])


@_target("graph_lockstep", "full-graph lockstep >= 0.6 x 1e6 / floor.echo_rtt_us.p50 cycles/s", ">=")
def _t_lockstep(r):
    v = _both(_get(r, "lockstep.graph_cycles_per_s"), _get(r, "floor.echo_rtt_us.p50"))
    return v and (v[0], 0.6 * 1e6 / v[1])


def _fifo_note(r) -> str | None:
    """Why the realtime run is not the one the targets speak of (bridge and controller not at
    SCHED_FIFO), or None."""
    fifo = _get(r, "realtime.under_fifo")
    if fifo is None:
        fifo = under_fifo(_get(r, "realtime.scheduling"))
    if fifo is False:
        return "not judged: the realtime run did not get SCHED_FIFO for bridge and controller (realtime.scheduling)"
    return None


@_target("realtime_success", "realtime (bridge, controller at SCHED_FIFO) success rate >= floor.echo_on_time - 0.005",
         ">=")
def _t_success(r):
    v = _both(_get(r, "realtime.success_rate"), _get(r, "floor.echo_on_time"))
    return v and (v[0], v[1] - 0.005, _fifo_note(r))


@_target("realtime_violations", "realtime (SCHED_FIFO) FCI errors == 0, unless the wake-up probe saw a stall >= 20 ms "
         "in that window", "<=")
def _t_violations(r):
    v = _get(r, "realtime.violations")
    if v is None:
        return None
    note = _fifo_note(r)
    stalls = _get(r, "floor.stalls_over_20ms")
    if note is None and v > 0 and stalls:
        note = (f"not judged: the machine stalled (the wake-up probe saw {stalls} stall(s) >= 20 ms, max "
                f"{_f(_get(r, 'floor.wakeup_latency_us.max'))} µs, in the same window)")
    return (v, 0, note)


@_target("memory", "RSS growth of every node after start-up <= 1 MB over the realtime run", "<=")
def _t_memory(r):
    rss = _get(r, "realtime.rss_mb")
    if not isinstance(rss, Mapping) or not rss:
        return None
    growth = [v["end"] - v["start"] for v in rss.values()
              if isinstance(v, Mapping) and v.get("start") is not None and v.get("end") is not None]
    return (max(growth), 1.0) if growth else None


@_target("offline_panda", "offline Panda loop >= 25 x real time", ">=")
def _t_panda(r):
    v = _get(r, "offline_rtf.panda")
    return None if v is None else (v, 25.0)


@_target("offline_twolink", "offline 2-DOF loop >= 200 x real time", ">=")
def _t_twolink(r):
    v = _get(r, "offline_rtf.twolink")
    return None if v is None else (v, 200.0)


@_target("offline_setup", "offline set-up (the slowest of offline_setup_s) <= 1 s", "<=")
def _t_setup(r):
    v = _get(r, "offline_setup_s")
    if isinstance(v, Mapping):
        vals = [x for x in v.values() if isinstance(x, (int, float))]
        v = max(vals) if vals else None
    return None if v is None else (v, 1.0)


def _pace_note(r) -> str | None:
    held = _get(r, "fci_peer.server_held_pace")
    if held is False:
        return (f"not judged: franka-sim did not hold its pace ({_f(_get(r, 'fci_peer.server_pace'), 3)} of "
                f"{_f(_get(r, 'fci_peer.server_pace_asked'), 2)} x real time)")
    return None


@_target("fci_peer_answered", "fci_peer answered in cycle >= floor.echo_on_time - 0.005, where franka-sim held "
         "its pace", ">=")
def _t_fci_answered(r):
    v = _both(_get(r, "fci_peer.answered_in_cycle"), _get(r, "floor.echo_on_time"))
    return v and (v[0], v[1] - 0.005, _pace_note(r))


@_target("fci_peer_violations", "fci_peer FCI errors == 0, where franka-sim held its pace", "<=")
def _t_fci_violations(r):
    v = _get(r, "fci_peer.violations")
    return None if v is None else (v, 0, _pace_note(r))


@_target("make_run", "make run (8 s lockstep, adbsmc run from start to exit) <= 15 s wall", "<=")
def _t_make_run(r):
    v = _get(r, "make_run.wall_s")
    return None if v is None else (v, 15.0)


def evaluate_targets(record: Mapping) -> dict:
    """{name: {rule, value, bound, pass, note}} for every target of :data:`TARGETS`; ``pass`` is None
    (and value/bound None) when an input was not measured, and None with value, bound and a ``note``
    when the target's condition does not hold (a realtime run without SCHED_FIFO, a machine stall in
    the window, a franka-sim that lost its pace). Each is a pure function of the record."""
    out = {}
    for name, (text, fn, cmp) in TARGETS.items():
        vb = fn(record)
        if not vb:
            out[name] = {"rule": text, "value": None, "bound": None, "pass": None, "note": None}
            continue
        value, bound = float(vb[0]), float(vb[1])
        note = vb[2] if len(vb) > 2 else None
        ok = value <= bound if cmp == "<=" else value >= bound
        out[name] = {"rule": text, "value": value, "bound": bound, "pass": None if note else bool(ok), "note": note}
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
    for key, what in (("adbsmc", "ADBSMC"), ("adbsmc_cdr", "ADBSMC, states as raw CDR views")):
        nc = _get(record, f"node_cycle_us.{key}")
        if nc:
            rows.append((f"controller node cycle, no middleware ({what}) p50 / p99 [µs]",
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
    rows.append((f"realtime full graph, {_f(rt.get('duration_s'))} s: success rate", _f(rt.get("success_rate"), 4),
                 f"{_f(_get(record, 'floor.echo_on_time'), 4)} (echo on time)", ""))
    rows.append(("realtime: missed / max consecutive / FCI errors / bridge overruns",
                 f"{rt.get('missed')} / {rt.get('max_consecutive_missed')} / {rt.get('violations')} / "
                 f"{rt.get('bridge_overruns', '-')}", "", ""))
    rtt = rt.get("rtt_us") or {}
    rows.append(("realtime round trip p50 / p99 / max [µs]",
                 f"{_f(rtt.get('p50'))} / {_f(rtt.get('p99'))} / {_f(rtt.get('max'))}",
                 f"{_f(fe)} / {_f(_get(record, 'floor.echo_rtt_us.p99'))}", f"{_f(ratio(rtt.get('p50'), fe))}x"))
    for node, v in (rt.get("rss_mb") or {}).items():
        rows.append((f"RSS {node} start -> end [MB]", f"{_f(v.get('start'))} -> {_f(v.get('end'))}", "", ""))
    rows.extend(_accounting_rows(record))
    for key, label in (("panda", "offline Panda"), ("twolink", "offline 2-DOF")):
        rows.append((f"{label}: loop [x real time] / set-up [s]",
                     f"{_f(_get(record, f'offline_rtf.{key}'))} / {_f(_get(record, f'offline_setup_s.{key}'), 2)}",
                     "", ""))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append("")
    lines.append("targets (issue 15, ratios to the floor measured in this run):")
    for name, t in (record.get("targets") or {}).items():
        verdict = {True: "PASS", False: "FAIL", None: "n/a "}[t["pass"]]
        lines.append(f"  {verdict}  {name:<20} {_f(t['value'], 3):>10} vs {_f(t['bound'], 3):>10}   {t['rule']}")
        if t.get("note"):
            lines.append(f"        {t['note']}")
    return "\n".join(lines)


def _nodes_text(d: Mapping | None, digits: int = 0, nodes: Sequence[str] = GRAPH_NODES) -> str:
    if not isinstance(d, Mapping):
        return "-"
    return " / ".join(_f(d.get(n), digits) for n in nodes)


def _accounting_rows(record: Mapping) -> list[tuple[str, str, str, str]]:
    """Table rows of issue 15's keys: CPU and wake-ups per step, the wake-up probe, the scheduling,
    the default-scheduling realtime run, the hardware path, ``make run``."""
    rows = []
    echo_cpu = _get(record, "floor.echo_cpu_us_per_round_trip")
    echo_parts = _get(record, "floor.echo_cpu_us") or {}
    floor_txt = f"echo {_f(echo_parts.get('ping'), 0)} + {_f(echo_parts.get('pong'), 0)} = {_f(echo_cpu, 0)}"
    for run in ("lockstep", "realtime"):
        cpu = _get(record, f"{run}.cpu_us_per_step")
        total = None if not isinstance(cpu, Mapping) else cpu.get("total")
        rows.append((f"{run} CPU per step, bridge / controller / injector / recorder = total [µs]",
                     f"{_nodes_text(cpu)} = {_f(total, 0)}", floor_txt + " per round trip",
                     f"{_f(None if not echo_cpu or total is None else total / echo_cpu, 2)}x"))
        rows.append((f"{run} wake-ups per step (voluntary context switches, all threads)",
                     _nodes_text(_get(record, f"{run}.wakeups_per_step"), 1), "", ""))
    after = _get(record, "lockstep.cpu_s_after_last_step")
    if isinstance(after, Mapping):
        rows.append(("lockstep CPU after the last step (drain, shutdown) [s]", _nodes_text(after, 2), "", ""))
    sch = _get(record, "realtime.scheduling")
    if isinstance(sch, Mapping):
        txt = ", ".join(f"{n} {v['policy'].replace('SCHED_', '')} {v['priority']}" for n in GRAPH_NODES
                        if isinstance((v := sch.get(n)), Mapping))
        rows.append(("realtime scheduling (main thread)", txt or "-", "", ""))
    probe = _get(record, "floor.wakeup_probe") or {}
    rows.append((f"machine wake-up latency p99 / max [µs], stalls >= 20 ms ({probe.get('tool') or '-'}, "
                 f"{probe.get('policy') or '-'} {probe.get('priority') or ''})", "-",
                 f"{_f(_get(record, 'floor.wakeup_latency_us.p99'))} / {_f(_get(record, 'floor.wakeup_latency_us.max'))}"
                 f", {_get(record, 'floor.stalls_over_20ms')}", ""))
    rd = _get(record, "realtime_default")
    if isinstance(rd, Mapping) and not rd.get("skipped"):
        rows.append((f"realtime, default scheduling, {_f(rd.get('duration_s'))} s: success / FCI errors",
                     f"{_f(rd.get('success_rate'), 4)} / {rd.get('violations')}",
                     f"{_f(_get(record, 'floor.echo_on_time'), 4)} (echo on time)", ""))
    fp = _get(record, "fci_peer")
    if isinstance(fp, Mapping) and not fp.get("skipped"):
        rtt = fp.get("rtt_us") or {}
        rows.append((f"fci_peer {_f(fp.get('duration_s'))} s: answered in cycle / success / lost / FCI errors",
                     f"{_f(fp.get('answered_in_cycle'), 4)} / {_f(fp.get('success_rate'), 4)} / {fp.get('lost')} / "
                     f"{fp.get('violations')}", f"{_f(_get(record, 'floor.echo_on_time'), 4)} (echo on time)", ""))
        rows.append(("fci_peer round trip p50 / p99 / max [µs], franka-sim pace",
                     f"{_f(rtt.get('p50'))} / {_f(rtt.get('p99'))} / {_f(rtt.get('max'))}, "
                     f"{_f(fp.get('server_pace'), 3)} of {_f(fp.get('server_pace_asked'), 2)}", "", ""))
    elif isinstance(fp, Mapping):
        rows.append(("fci_peer", f"skipped: {fp.get('skipped')}", "", ""))
    mr = _get(record, "make_run")
    if isinstance(mr, Mapping):
        rows.append(("make run: wall / after the last step [s]",
                     f"{_f(mr.get('wall_s'))} / {_f(mr.get('after_last_step_s'))}", "", ""))
    return rows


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


def time_node_cycle(n_steps: int = 10000, name: str = "adbsmc", source: str = "array") -> np.ndarray:
    """Wall time [s] of the controller node's cycle without the middleware:
    :meth:`~adbsmc_ros.core.control_loop.ControlLoop.answer` (name mapping of a JointState-like
    state, checks, reference, law + observer, smooth start, applied torque, internals) on the Panda,
    ``n_steps`` consecutive states along the reference. ``source``: ``"array"`` (array.array fields, as
    an rclpy message) or ``"cdr"`` (what the node reads: the views of ``JointStateReader`` on received
    CDR bytes, float64 at offset 4 mod 8; the read itself is not timed)."""
    import array

    from adbsmc_ros.core.models import PinocchioModel
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.control_loop import ControlLoop

    if source not in ("array", "cdr"):
        raise ValueError(f"time_node_cycle: unknown source {source!r} (array, cdr)")
    setup = load_panda_setup()
    ctrl = setup.make_controller(name, PinocchioModel())
    loop = ControlLoop(ctrl, setup.reference, list(setup.joint_names), setup.control_dt, 900.0, 0.0)
    dt_ns = int(round(setup.control_dt * 1e9))
    idx = np.arange(ctrl.n)
    states = []
    if source == "cdr":
        from adbsmc_ros.ros.cdr import JointStateCodec, JointStateReader

        codec, reader = JointStateCodec(setup.joint_names), JointStateReader(setup.joint_names)
    for k in range(n_steps):
        r = setup.reference(k * setup.control_dt)
        q = r.q_d + 2e-3 * np.sin(3e-3 * k + idx)
        if source == "cdr":
            codec.position[:], codec.velocity[:] = q, r.dq_d
            codec.set_stamp(k * dt_ns)
            v = reader.read(codec.to_bytes())  # a view on bytes, as the node's raw subscription gets
            states.append((v.name, k * dt_ns, v.position, v.velocity))
        else:
            states.append((list(setup.joint_names), k * dt_ns, array.array("d", q), array.array("d", r.dq_d)))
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
        from adbsmc_ros.offline.panda import run_offline

        T = 8.0 if duration is None else float(duration)
        info = run_offline("adbsmc", "impact", duration=T).info
        setup_s = info["setup_s"]
    elif which == "twolink":
        from adbsmc_ros.offline.two_dof import load_paper_config, run_case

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
    """The two-process ping-pong (:mod:`adbsmc_ros.bench.echo`) on a private domain, with our
    nodes' EventsExecutor (``executor="single"``: SingleThreadedExecutor, for comparison)."""
    from adbsmc_ros.bench.accounting import ProcSampler
    from adbsmc_ros.graph.supervisor import Graph

    out = os.path.join(os.path.abspath(workdir), f"echo_{executor}.json")
    sampler = ProcSampler(period=SAMPLE_PERIOD).start()
    with Graph(log_dir=os.path.join(workdir, "logs")) as g:
        node = g.start_node("pong", "adbsmc_ros.bench.echo", args=["pong", "--executor", executor],
                            expect_exit=False)
        sampler.add("pong", node.pid)
        g.wait_for_output("pong", r"pong: ready", timeout=60)
        node = g.start_node("ping", "adbsmc_ros.bench.echo", args=["ping", "--seconds", str(seconds), "--out",
                                                                         out, "--executor", executor])
        sampler.add("ping", node.pid)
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
    sampler.stop()
    with open(out, encoding="utf-8") as fh:
        e = json.load(fh)
    cpu = None
    if e.get("t_first_ns") and e.get("t_last_ns"):
        cpu = echo_cpu(sampler.samples, e["t_first_ns"], e["t_last_ns"], e["pings"])
    return {"rtt_us": percentiles_us(e["rtt_ns"], 1e-9), "on_time": e["on_time"], "pings": e["pings"],
            "lost": e["lost"], "cpu_us_per_round_trip": cpu}


#: s between two CPU samples of a node process (/proc/<pid>/stat; its own resolution is 10 ms)
SAMPLE_PERIOD = 0.02
#: ns a window's edge may lie beyond a process's last (or before its first) CPU sample: the bridge
#: exits a few ms after its last step, possibly before the next sample; what it spent in between
#: (< SAMPLE_PERIOD of CPU) is then missing from the window
WINDOW_SLACK_NS = int(3 * SAMPLE_PERIOD * 1e9)


def echo_cpu(samples: Mapping, t0_ns: int, t1_ns: int, round_trips: int) -> dict:
    """{ping, pong, total}: CPU µs per round trip of the two echo processes over the measured window."""
    from adbsmc_ros.bench.accounting import per_step

    return per_step({k: samples.get(k, []) for k in ("ping", "pong")}, t0_ns, t1_ns, round_trips,
                    slack=WINDOW_SLACK_NS)


def bridge_lockstep(seconds: float, workdir: str) -> dict:
    """Bridge + the controller node running the lightest law (joint impedance) in lockstep: the bridge's
    summary (the two-process loop without injector and recorder)."""
    from adbsmc_ros.graph.supervisor import Graph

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


def _threads_fifo(pid: int) -> tuple[int, int]:
    """(threads at SCHED_FIFO, threads) of a process."""
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return 0, 0
    fifo = 0
    for tid in tids:
        try:
            fifo += os.sched_getscheduler(tid) == os.SCHED_FIFO
        except OSError:
            pass
    return fifo, len(tids)


class _GraphMonitor:
    """What the bench watches while a graph runs (``run_graph``'s ``monitor``): every node's CPU and
    threads from its start (:class:`~adbsmc_ros.bench.accounting.ProcSampler`), its memory
    (:class:`_RssMonitor`, optional), each node's scheduling once the controller has answered its
    first state, and — with ``probe_path`` — the wake-up probe from then to the bridge's end."""

    def __init__(self, rss: _RssMonitor | None = None, probe_path: str | None = None, log=None):
        from adbsmc_ros.bench.accounting import ProcSampler

        self.sampler = ProcSampler(period=SAMPLE_PERIOD).start()
        self.rss = rss
        self.probe_path = probe_path
        self.probe = None
        self.probe_window_ns: list[int | None] = [None, None]
        self.scheduling: dict = {}
        self.answered = False
        self.log = log

    def __call__(self, graph, when: str) -> None:
        from adbsmc_ros.bench.accounting import WakeupProbe, scheduling_of

        for name, node in graph.nodes.items():
            self.sampler.add(name, node.pid)
        if self.rss is not None:
            self.rss(graph, when)
        if not self.answered and "controller" in graph.nodes and \
                "first state answered" in graph.nodes["controller"].output()[-20000:]:
            self.answered = True
            for name, node in graph.nodes.items():
                sch = scheduling_of(node.pid)
                if sch is not None:
                    sch["threads_fifo"], sch["threads"] = _threads_fifo(node.pid)
                self.scheduling[name] = sch
            if self.probe_path:
                self.probe = WakeupProbe(self.probe_path).start()
                self.probe_window_ns[0] = time.perf_counter_ns()
                if self.log:
                    self.log(f"wake-up probe: {self.probe.used} at SCHED_FIFO {self.probe.priority}, every "
                             f"{self.probe.interval_us} µs")
        if when == "end":
            self.stop_probe()

    def stop_probe(self) -> None:
        if self.probe is not None and self.probe_window_ns[1] is None:
            self.probe_window_ns[1] = time.perf_counter_ns()
            self.probe.stop()

    def close(self) -> None:
        self.stop_probe()
        self.sampler.stop()

    def wakeup(self) -> dict | None:
        if self.probe is None:
            return None
        w = self.probe_window_ns
        return {**self.probe.result(), "window_s": (w[1] - w[0]) * 1e-9 if None not in w else None}


def graph_accounting(samples: Mapping, thread_samples: Mapping, summary: Mapping,
                     nodes: Sequence[str] = GRAPH_NODES) -> dict:
    """Per-step accounting of a graph run from the bridge summary's window (``t_first_command_ns``,
    ``t_end_ns``: the stepping interval) and the samplers' series:

    * ``cpu_us_per_step.{node,total}`` — utime + stime over the window / steps in it
      (``cycles_since_first_command``);
    * ``wakeups_per_step.{node}`` — voluntary context switches of all the node's threads / steps;
    * ``threads.{node}.{thread name}`` — the same per thread name (``cpu_us``, ``wakeups``, ``threads``);
    * ``cpu_s_after_last_step.{node}`` — CPU from the last step to the process's end: what the steps
      left behind (a recorder's backlog drained after the bridge stopped) and the shutdown.

    Keys are None when the summary has no window (a bridge that does not report it)."""
    from adbsmc_ros.bench.accounting import CLK_TCK, per_step, threads_per_step, value_at

    t0, t1 = summary.get("t_first_command_ns"), summary.get("t_end_ns")
    steps = summary.get("cycles_since_first_command") or 0
    empty = {"cpu_us_per_step": {**{n: None for n in nodes}, "total": None},
             "wakeups_per_step": {n: None for n in nodes}, "threads": {}, "cpu_s_after_last_step": {},
             "steps": steps, "window_s": None}
    if not (t0 and t1 and steps and t1 > t0):
        return {**empty, "note": "the bridge summary holds no stepping window (t_first_command_ns, t_end_ns)"}
    cpu = per_step({n: samples.get(n, []) for n in nodes}, t0, t1, steps, slack=WINDOW_SLACK_NS)
    tslack = WINDOW_SLACK_NS * 5
    threads = {n: threads_per_step(thread_samples.get(n, []), t0, t1, steps, slack=tslack) for n in nodes}
    after = {}
    for n in nodes:
        series = samples.get(n, [])
        v = value_at(series, t1, WINDOW_SLACK_NS)
        after[n] = None if v is None else (series[-1][1] - v) / CLK_TCK
    return {"cpu_us_per_step": cpu,
            "wakeups_per_step": {n: (threads[n].get("_all") or {}).get("wakeups") for n in nodes},
            "threads": threads, "cpu_s_after_last_step": after, "steps": steps, "window_s": (t1 - t0) * 1e-9}


def graph_lockstep(seconds: float, workdir: str, log=None) -> dict:
    """The full ``adbsmc run`` graph (bridge, ADBSMC, injector, recorder) in lockstep, impact scenario;
    ``info["accounting"]``: :func:`graph_accounting` of the run."""
    from adbsmc_ros.graph.run import run_graph

    mon = _GraphMonitor(log=log)
    try:
        res = run_graph("adbsmc", "impact", seconds, "lockstep", workdir, log=log, plots_on=False, monitor=mon)
    finally:
        mon.close()
    with open(os.path.join(workdir, "bridge.json"), encoding="utf-8") as fh:
        summary = json.load(fh)
    info = dict(res.info)
    info["accounting"] = graph_accounting(mon.sampler.samples, mon.sampler.thread_samples, summary)
    return info


#: s of realtime bridge time added for the controller's start-up (it answers from its first state on;
#: the statistics count from the first command, see :func:`realtime_record`)
REALTIME_STARTUP = 10.0


#: SCHED_FIFO priorities of the realtime run where the OS permits them (libfranka's 80 for the FCI
#: loop, the controller just below it); the wake-up probe runs above both (accounting.WakeupProbe)
RT_PRIORITIES = {"bridge": 80, "controller": 70}
#: RLIMIT_RTTIME [s] of every process the realtime stages start (soft: SIGXCPU, hard: SIGKILL): a
#: FIFO thread that runs this long without blocking is spinning (the 1 kHz loops block every cycle;
#: a node's start-up, FIFO from its parameters on, stays well below it)
RT_TIME_LIMIT_S = (2.0, 3.0)


def graph_realtime(seconds: float, workdir: str, log=None, rt_priorities: Mapping[str, int] | None = RT_PRIORITIES,
                   probe: bool = True) -> dict:
    """The full graph with ADBSMC in realtime (1 kHz wall clock): the bridge runs ``seconds`` +
    :data:`REALTIME_STARTUP`; bridge and controller at ``rt_priorities`` (``rt_priority``; None or {}:
    default scheduling), every process bounded by :data:`RT_TIME_LIMIT_S`; with ``probe`` the
    machine's wake-up latency over the same window. Returns the bridge's summary, the RSS of every
    node, the per-step accounting, what scheduling each node got and the probe's result."""
    from adbsmc_ros.bench.accounting import rt_time_limit
    from adbsmc_ros.graph.run import run_graph

    rtp = dict(rt_priorities or {})
    mon = _GraphMonitor(rss=_RssMonitor(log=log), probe_path=os.path.join(workdir, "wakeup.txt") if probe else None,
                        log=log)
    bp = {"rt_priority": rtp["bridge"]} if rtp.get("bridge") else None
    cp = {"rt_priority": rtp["controller"]} if rtp.get("controller") else None
    os.makedirs(workdir, exist_ok=True)
    try:
        with rt_time_limit(*RT_TIME_LIMIT_S):
            res = run_graph("adbsmc", "impact", seconds + REALTIME_STARTUP, "realtime", workdir, log=log,
                            plots_on=False, monitor=mon, bridge_params=bp, controller_params=cp)
    finally:
        mon.close()
    with open(os.path.join(workdir, "bridge.json"), encoding="utf-8") as fh:
        summary = json.load(fh)
    return {"summary": summary, "rss_mb": mon.rss.rss, "info": res.info,
            "accounting": graph_accounting(mon.sampler.samples, mon.sampler.thread_samples, summary),
            "scheduling": {"requested": rtp, **mon.scheduling}, "wakeup": mon.wakeup()}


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
        "rate_limited": _first(s, "fci.rate_limited"),
        "rate_limited_after_loss": _first(s, "fci.rate_limited_after_loss"),
        "rtt_us": {"p50": lat.get("p50_us"), "p99": lat.get("p99_us"), "max": lat.get("max_us")},
        "rss_mb": {k: {"start": v.get("start"), "end": v.get("end"), "max": v.get("max")}
                   for k, v in rt["rss_mb"].items()},
        "cpu_us_per_step": (rt.get("accounting") or {}).get("cpu_us_per_step"),
        "wakeups_per_step": (rt.get("accounting") or {}).get("wakeups_per_step"),
        "scheduling": rt.get("scheduling"),
        "under_fifo": under_fifo(rt.get("scheduling")),
        "wakeup": rt.get("wakeup"),
    }


def under_fifo(scheduling: Mapping | None, nodes: Sequence[str] = ("bridge", "controller")) -> bool | None:
    """True when every one of ``nodes`` ran at SCHED_FIFO (main thread), False when one did not, None
    when not recorded."""
    if not isinstance(scheduling, Mapping):
        return None
    got = [scheduling.get(n) for n in nodes]
    if any(not isinstance(g, Mapping) for g in got):
        return None
    return all(g.get("policy") == "SCHED_FIFO" for g in got)


# -- the hardware path: fci_bridge + controller against franka-sim -------------------------------------

#: s of robot time of the fci_peer stage (issue 15: 30 s at the robot's pace)
FCI_PEER_SECONDS = 30.0
#: nice value of franka-sim in the fci_peer stage (where permitted): it plays the robot, whose side of
#: FCI is a real-time system; as in the fci_bridge tests (test/conftest.py LOOP_NICENESS)
FCI_PEER_SERVER_NICENESS = -10
#: SCHED_FIFO priority of franka-sim in the fci_peer stage where permitted (the robot's side of FCI is
#: a real-time system on its own computer; here it shares the cores with bridge and controller): below
#: them (bridge 80, controller 70), so that it takes what they leave and never preempts their answer.
#: At load ~10 on this 2-core VM, 10 s runs: nice -10 alone kept 0.46 of real time (answered 0.74),
#: FIFO 60 0.976 (answered 0.95), FIFO 85 above them 0.964 (answered 0.67)
FCI_PEER_SERVER_PRIORITY = 60
#: franka-sim held its pace when its achieved pace is at least this fraction of the pace asked for:
#: 1 % of 30 s is 300 ms of lost wall time — more than a few 20 ms stalls of a Python server
SERVER_PACE_HELD = 0.99


def fci_peer(seconds: float, workdir: str, log=None, real_time_factor: float = 1.0,
             rt_priorities: Mapping[str, int] | None = RT_PRIORITIES,
             server_rt_priority: int = FCI_PEER_SERVER_PRIORITY) -> dict:
    """``fci_bridge`` + the ADBSMC controller (config/fr3.yaml) against franka-sim for ``seconds`` of robot
    time at ``real_time_factor`` (1.0: the robot's pace), franka-sim enforcing FCI's 20-lost-cycle rule,
    bridge and controller at ``rt_priorities`` where permitted, franka-sim at SCHED_FIFO
    ``server_rt_priority`` (:data:`FCI_PEER_SERVER_PRIORITY`; where not permitted nice
    :data:`FCI_PEER_SERVER_NICENESS`); every process in franka-sim's network namespace
    (:class:`~adbsmc_ros.graph.franka_sim_peer.FrankaSimPeer`). Returns the bridge's summary, the
    server's statistics (``serve --stats``) and the scheduling each got, or ``{"skipped": reason}``
    where franka-sim is not installed."""
    from adbsmc_ros.bench.accounting import rt_time_limit, scheduling_of
    from adbsmc_ros.graph.franka_sim_peer import FrankaSimPeer, fr3_mjcf_path, franka_sim_python
    from adbsmc_ros.graph.supervisor import Graph

    if not (franka_sim_python().exists() and fr3_mjcf_path().exists()):
        return {"skipped": f"franka-sim is not installed ({franka_sim_python()}, {fr3_mjcf_path()}): make franka-sim"}
    workdir = os.path.abspath(workdir)
    os.makedirs(workdir, exist_ok=True)
    stats_path, summary_path = os.path.join(workdir, "server_stats.json"), os.path.join(workdir, "fci_bridge.json")
    for p in (stats_path, summary_path):
        if os.path.exists(p):
            os.remove(p)
    rtp = dict(rt_priorities or {})
    peer = FrankaSimPeer(os.path.join(workdir, "franka_sim.log"), enforce_comm_constraints=True,
                         niceness=FCI_PEER_SERVER_NICENESS, real_time_factor=real_time_factor, stats_path=stats_path,
                         rt_priority=server_rt_priority)
    sched: dict = {"requested": rtp}
    with rt_time_limit(*RT_TIME_LIMIT_S):
        peer.start()
        try:
            sched["franka_sim"] = scheduling_of(peer.pid)
            with Graph(log_dir=os.path.join(workdir, "logs"), argv_prefix=peer.netns_prefix) as g:
                cp = {"config": "fr3", "use_sim_time": True, "controller": "adbsmc"}
                if rtp.get("controller"):
                    cp["rt_priority"] = rtp["controller"]
                g.start_node("controller", "adbsmc_ros.nodes.controller_node", params=cp, expect_exit=False)
                g.wait_for_output("controller", "ready:", timeout=120)
                bp = {"robot_ip": "127.0.0.1", "duration": float(seconds), "summary_path": summary_path,
                      "wait_for_subscribers": 1}
                if rtp.get("bridge"):
                    bp["rt_priority"] = rtp["bridge"]
                g.start_node("bridge", "adbsmc_ros.hardware.fci_bridge", params=bp)
                g.wait_for_output("bridge", "ready: torque control", timeout=120)
                for name in ("bridge", "controller"):
                    sched[name] = scheduling_of(g.nodes[name].pid)
                if log:
                    log(f"fci_peer: torque control on franka-sim at {real_time_factor:g} x real time, {seconds:g} s")
                g.wait("bridge", timeout=120.0 + 5.0 * seconds)
                g.stop("controller")
        finally:
            peer.stop()
    with open(summary_path, encoding="utf-8") as fh:
        summary = json.load(fh)
    server = None
    if os.path.exists(stats_path):
        with open(stats_path, encoding="utf-8") as fh:
            server = json.load(fh)
    return {"summary": summary, "server": server, "scheduling": sched, "real_time_factor": real_time_factor}


def fci_peer_record(res: Mapping) -> dict:
    """The ``fci_peer`` block of the record from :func:`fci_peer`'s result (tolerant of the bridge
    summary's layout; a key the summary or the server does not give is None):

    ``answered_in_cycle`` (the bridge's cycles whose own tagged command came within ``command_wait``,
    / its cycles), ``success_rate`` (franka-sim's active cycles answered in time / all of them: FCI's
    success rate over the run), ``lost`` (franka-sim's lost cycles), ``violations`` (the bridge's
    control exceptions: ``communication_constraints_violation``, reflexes), ``rtt_us`` (franka-sim:
    state about to be sent → the command echoing it received, the robot's view, franka-sim's own
    delays — its GIL — included; ``bridge_rtt_us`` is the bridge's own when its summary has
    ``latency``), ``server_pace`` (franka-sim's robot s per wall s) and whether it ``held`` the pace
    asked for (:data:`SERVER_PACE_HELD`)."""
    if res.get("skipped"):
        return {"skipped": res["skipped"], **{k: None for k in ("answered_in_cycle", "success_rate", "lost",
                                                                 "violations", "server_pace", "server_held_pace")},
                "rtt_us": {"p50": None, "p99": None, "max": None}}
    s = res.get("summary") or {}
    st = res.get("server") or {}
    cycles = _first(s, "cycles", "fci.cycles")
    answered = _first(s, "answered_in_cycle", "fci.answered_in_cycle")
    events = s.get("error_events") or []
    names = set()
    for e in events:
        names.update(e.get("errors") or ([e["error"]] if e.get("error") else ["?"]))
    active, lost = st.get("active_cycles"), st.get("lost_cycles")
    pace, asked = st.get("pace"), float(res.get("real_time_factor") or 1.0)
    t0, t1 = s.get("robot_time_start"), s.get("robot_time")
    rtt = st.get("rtt_us") or {}
    return {
        "duration_s": (t1 - t0) if t0 is not None and t1 is not None else None,
        "cycles": cycles,
        "answered_in_cycle": (answered / cycles) if answered is not None and cycles else None,
        "success_rate": ((active - lost) / active) if active and lost is not None else None,
        "lost": lost,
        "violations": len(events) if "error_events" in s else None,
        "violation_names": sorted(names),
        "server_violations": st.get("violations"),
        "rtt_us": {"p50": rtt.get("p50"), "p99": rtt.get("p99"), "max": rtt.get("max")},
        "server_send_us": st.get("send_us"),
        "bridge_rtt_us": ({k: (s.get("latency") or {}).get(f"{k}_us") for k in ("p50", "p99", "max")}
                          if isinstance(s.get("latency"), Mapping) else None),
        "server_pace": pace,
        "server_pace_asked": asked,
        "server_held_pace": None if pace is None else bool(pace >= SERVER_PACE_HELD * asked),
        "state_gap_us": st.get("state_gap_us"),
        "bridge": {k: s.get(k) for k in ("missed_cycles", "command_timeouts", "control_exceptions",
                                         "control_command_success_rate", "commands_accepted")},
        "scheduling": res.get("scheduling"),
    }


# -- `make run` as a user runs it ---------------------------------------------------------------------

def make_run(workdir: str, log=None) -> dict:
    """What ``make run`` runs — ``adbsmc run`` (ADBSMC, impact, 8 s, lockstep, plots) in a fresh
    process — timed from start to exit: ``wall_s``, and ``after_last_step_s`` (from the bridge's last
    step to the exit: the recorder's drain, the bag read, metrics and plots)."""
    import subprocess
    import sys

    out = os.path.join(os.path.abspath(workdir), "run")
    exe = os.path.join(os.path.dirname(sys.executable), "adbsmc")
    argv = [exe] if os.path.exists(exe) else [sys.executable, "-c", "import sys; from adbsmc_ros.cli import main; "
                                                                    "sys.exit(main())"]
    argv += ["run", "--out", out]
    os.makedirs(workdir, exist_ok=True)
    t0 = time.perf_counter_ns()
    with open(os.path.join(workdir, "make_run.log"), "w", encoding="utf-8") as fh:
        rc = subprocess.run(argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL).returncode
    t1 = time.perf_counter_ns()
    after = sps = None
    try:
        with open(os.path.join(out, "bridge.json"), encoding="utf-8") as fh:
            s = json.load(fh)
        if s.get("t_end_ns"):
            after = (t1 - s["t_end_ns"]) * 1e-9
        sps = s.get("steps_per_second")
    except (OSError, ValueError):
        pass
    if rc != 0:
        raise RuntimeError(f"adbsmc run exited with {rc} (log {os.path.join(workdir, 'make_run.log')})")
    return {"wall_s": (t1 - t0) * 1e-9, "after_last_step_s": after, "steps_per_second": sps, "returncode": rc}


# -- a profile of every node's cycle ------------------------------------------------------------------

def _pyspy() -> str | None:
    import shutil
    import sys

    exe = os.path.join(os.path.dirname(sys.executable), "py-spy")
    return exe if os.path.exists(exe) else shutil.which("py-spy")


class _Profiler(_GraphMonitor):
    """:class:`_GraphMonitor` that also attaches ``py-spy record --native --format raw`` to every node
    once the controller has answered its first state, and stops it (SIGINT: it writes) when the
    bridge is done."""

    def __init__(self, workdir: str, rate: int = 100, log=None):
        super().__init__(log=log)
        self.workdir, self.rate = workdir, int(rate)
        self.spies: dict = {}

    def __call__(self, graph, when: str) -> None:
        import subprocess

        was = self.answered
        super().__call__(graph, when)
        if self.answered and not was:
            for name, node in graph.nodes.items():
                path = os.path.join(self.workdir, f"pyspy_{name}.txt")
                fh = open(os.path.join(self.workdir, f"pyspy_{name}.log"), "w", encoding="utf-8")
                self.spies[name] = (subprocess.Popen(
                    [_pyspy(), "record", "--pid", str(node.pid), "--rate", str(self.rate), "--native",
                     "--threads", "--format", "raw", "--output", path], stdout=fh, stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL, start_new_session=True), fh, path)
        if when == "end":
            self.stop_spies()

    def stop_spies(self) -> None:
        import signal
        import subprocess

        for p, _fh, _ in self.spies.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p, fh, _ in self.spies.values():
            try:
                p.wait(30.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            fh.close()

    def close(self) -> None:
        self.stop_spies()
        super().close()


def profile_graph(seconds: float, workdir: str, log=None, rate: int = 100, top: int = 12,
                  reference: Mapping | None = None) -> dict:
    """The lockstep ``adbsmc run`` graph with py-spy on every node: for each node the top items of its
    main thread (rclpy's executor, every callback) — where it was (``self``) and what was on its stack
    (``inclusive``) — as fractions of its active samples and as µs per step (fraction × the main
    thread's CPU per step), with the node's CPU and wake-ups per step by thread.

    py-spy ``--native`` stops every thread of a node at each sample (ptrace), which slows the graph
    and adds wake-ups: the per-step figures come from ``reference`` (:func:`graph_accounting` of an
    unprofiled run, e.g. the bench's lockstep stage) when given, else from this run (then inflated).
    Also writes ``DIR/profile.md``. ``{"skipped": reason}`` without py-spy."""
    from adbsmc_ros.bench.accounting import pyspy_top
    from adbsmc_ros.graph.run import run_graph

    if _pyspy() is None:
        return {"skipped": "py-spy is not installed (pip install -c constraints.txt py-spy)"}
    workdir = os.path.abspath(workdir)
    os.makedirs(workdir, exist_ok=True)
    mon = _Profiler(workdir, rate=rate, log=log)
    try:
        run_graph("adbsmc", "impact", seconds, "lockstep", workdir, log=log, plots_on=False, monitor=mon)
    finally:
        mon.close()
    with open(os.path.join(workdir, "bridge.json"), encoding="utf-8") as fh:
        summary = json.load(fh)
    own = graph_accounting(mon.sampler.samples, mon.sampler.thread_samples, summary)
    ref = reference if reference and (reference.get("cpu_us_per_step") or {}).get("total") else None
    acc = ref or own
    nodes = {}
    for name in GRAPH_NODES:
        th = acc["threads"].get(name) or {}
        main_us = (th.get("main") or {}).get("cpu_us")
        raw = ""
        if name in mon.spies and os.path.exists(mon.spies[name][2]):
            with open(mon.spies[name][2], encoding="utf-8", errors="replace") as fh:
                raw = fh.read()
        t = pyspy_top(raw, n=top, thread="MainThread") if raw else {"samples": 0, "active": 0, "self": [],
                                                                     "inclusive": [], "idle_fraction": None}
        nodes[name] = {
            "cpu_us_per_step": acc["cpu_us_per_step"].get(name), "wakeups_per_step": acc["wakeups_per_step"].get(name),
            "threads": th, "samples": t["samples"], "active_samples": t["active"], "idle_fraction": t["idle_fraction"],
            "self": [(k, f, None if main_us is None else f * main_us) for k, f in t["self"]],
            "inclusive": [(k, f, None if main_us is None else f * main_us) for k, f in t["inclusive"]],
        }
    out = {"steps_per_second": summary.get("steps_per_second"), "steps": own["steps"], "nodes": nodes,
           "cpu_us_per_step": acc["cpu_us_per_step"], "per_step_from": "reference run" if ref else "profiled run",
           "profiled_cpu_us_per_step": own["cpu_us_per_step"], "rate_hz": rate}
    with open(os.path.join(workdir, "profile.md"), "w", encoding="utf-8") as fh:
        fh.write(format_profile(out))
    return out


def format_profile(prof: Mapping) -> str:
    """The profile as Markdown: per node, CPU and wake-ups per step by thread, then the top items."""
    lines = [f"lockstep graph under py-spy ({prof.get('rate_hz')} Hz, --native): {_f(prof.get('steps_per_second'))} "
             f"steps/s, {prof.get('steps')} steps; per-step figures from the {prof.get('per_step_from')}", ""]
    for name, n in (prof.get("nodes") or {}).items():
        idle = n.get("idle_fraction")
        lines.append(f"### {name}: {_f(n.get('cpu_us_per_step'))} µs CPU and {_f(n.get('wakeups_per_step'), 2)} "
                     f"wake-ups per step ({n.get('active_samples')} active of {n.get('samples')} py-spy samples of the "
                     f"main thread{'' if idle is None else f', {100 * idle:.0f} % waiting'})")
        lines.append("")
        lines.append("| thread | CPU µs / step | wake-ups / step | threads |")
        lines.append("|---|---:|---:|---:|")
        for tname, v in sorted((n.get("threads") or {}).items(), key=lambda kv: -kv[1]["cpu_us"]):
            if tname != "_all" and (v["cpu_us"] > 0 or v["wakeups"] >= 0.01):
                lines.append(f"| {tname} | {_f(v['cpu_us'])} | {_f(v['wakeups'], 2)} | {v['threads']} |")
        for kind, title in (("self", "where the thread was (leaf frame)"), ("inclusive", "on the stack")):
            lines.append("")
            lines.append(f"| {title} | share of samples | ≈ µs / step (of the main thread's CPU) |")
            lines.append("|---|---:|---:|")
            for label, frac, us in n.get(kind) or []:
                short = label if len(label) <= 100 else label[:60] + "…" + label[-39:]  # C++ templates
                lines.append(f"| `{short}` | {100 * frac:.1f} % | {_f(us)} |")
        lines.append("")
    return "\n".join(lines) + "\n"
