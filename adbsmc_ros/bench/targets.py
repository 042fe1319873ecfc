"""The bench record's schema and its judgement: the keys every record holds, the targets (each a pure
function of the record: a figure beside the floor it is judged against, measured in the same run), the
table. Unit-tested on constructed records; no test asserts a timing. Every key and target: docs/speed.md.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from adbsmc_ros.core.controllers import CONTROLLERS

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
                f"{fmt(_get(r, 'floor.wakeup_latency_us.max'))} µs, in the same window)")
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
        return (f"not judged: franka-sim did not hold its pace ({fmt(_get(r, 'fci_peer.server_pace'), 3)} of "
                f"{fmt(_get(r, 'fci_peer.server_pace_asked'), 2)} x real time)")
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


def fmt(v, digits=1) -> str:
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
                 f"{fmt(fd, 2)} / {fmt(fd99, 2)}", "1"))
    for name, st in (_get(record, "controller_step_us") or {}).items():
        rows.append((f"{name} step p50 / p99 / max [µs]", f"{fmt(st['p50'])} / {fmt(st['p99'])} / {fmt(st['max'])}",
                     f"{fmt(fd, 2)} / {fmt(fd99, 2)}",
                     f"{fmt(ratio(st['p50'], fd))}x / {fmt(ratio(st['p99'], fd99))}x"))
    for key, what in (("adbsmc", "ADBSMC"), ("adbsmc_cdr", "ADBSMC, states as raw CDR views")):
        nc = _get(record, f"node_cycle_us.{key}")
        if nc:
            rows.append((f"controller node cycle, no middleware ({what}) p50 / p99 [µs]",
                         f"{fmt(nc['p50'])} / {fmt(nc['p99'])}", f"{fmt(fd, 2)} / {fmt(fd99, 2)}",
                         f"{fmt(ratio(nc['p50'], fd))}x / {fmt(ratio(nc['p99'], fd99))}x"))
    rows.append(("echo ping-pong round trip p50 / p99 [µs] (floor)", "-",
                 f"{fmt(fe)} / {fmt(_get(record, 'floor.echo_rtt_us.p99'))}", "1"))
    st = _get(record, "floor.echo_single_threaded")
    if st:
        rows.append(("echo with SingleThreadedExecutor p50 / p99 [µs], on time", "-",
                     f"{fmt(st['rtt_us']['p50'])} / {fmt(st['rtt_us']['p99'])}, {fmt(st['on_time'])}", ""))
    g = _get(record, "lockstep.graph_cycles_per_s")
    b = _get(record, "lockstep.bridge_cycles_per_s")
    echo_rate = None if not fe else 1e6 / fe
    rows.append(("lockstep full graph [cycles/s]", fmt(g), f"{fmt(echo_rate)} (1e6/echo p50)",
                 f"{fmt(ratio(g, echo_rate), 2)}x"))
    rows.append(("lockstep bridge + test controller [cycles/s]", fmt(b), f"{fmt(echo_rate)} (1e6/echo p50)",
                 f"{fmt(ratio(b, echo_rate), 2)}x"))
    rt = _get(record, "realtime") or {}
    rows.append((f"realtime full graph, {fmt(rt.get('duration_s'))} s: success rate", fmt(rt.get("success_rate"), 4),
                 f"{fmt(_get(record, 'floor.echo_on_time'), 4)} (echo on time)", ""))
    rows.append(("realtime: missed / max consecutive / FCI errors / bridge overruns",
                 f"{rt.get('missed')} / {rt.get('max_consecutive_missed')} / {rt.get('violations')} / "
                 f"{rt.get('bridge_overruns', '-')}", "", ""))
    rtt = rt.get("rtt_us") or {}
    rows.append(("realtime round trip p50 / p99 / max [µs]",
                 f"{fmt(rtt.get('p50'))} / {fmt(rtt.get('p99'))} / {fmt(rtt.get('max'))}",
                 f"{fmt(fe)} / {fmt(_get(record, 'floor.echo_rtt_us.p99'))}", f"{fmt(ratio(rtt.get('p50'), fe))}x"))
    for node, v in (rt.get("rss_mb") or {}).items():
        rows.append((f"RSS {node} start -> end [MB]", f"{fmt(v.get('start'))} -> {fmt(v.get('end'))}", "", ""))
    rows.extend(_accounting_rows(record))
    for key, label in (("panda", "offline Panda"), ("twolink", "offline 2-DOF")):
        rows.append((f"{label}: loop [x real time] / set-up [s]",
                     f"{fmt(_get(record, f'offline_rtf.{key}'))} / {fmt(_get(record, f'offline_setup_s.{key}'), 2)}",
                     "", ""))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append("")
    lines.append("targets (issue 15, ratios to the floor measured in this run):")
    for name, t in (record.get("targets") or {}).items():
        verdict = {True: "PASS", False: "FAIL", None: "n/a "}[t["pass"]]
        lines.append(f"  {verdict}  {name:<20} {fmt(t['value'], 3):>10} vs {fmt(t['bound'], 3):>10}   {t['rule']}")
        if t.get("note"):
            lines.append(f"        {t['note']}")
    return "\n".join(lines)


def _nodes_text(d: Mapping | None, digits: int = 0, nodes: Sequence[str] = GRAPH_NODES) -> str:
    if not isinstance(d, Mapping):
        return "-"
    return " / ".join(fmt(d.get(n), digits) for n in nodes)


def _accounting_rows(record: Mapping) -> list[tuple[str, str, str, str]]:
    """Table rows of issue 15's keys: CPU and wake-ups per step, the wake-up probe, the scheduling,
    the default-scheduling realtime run, the hardware path, ``make run``."""
    rows = []
    echo_cpu = _get(record, "floor.echo_cpu_us_per_round_trip")
    echo_parts = _get(record, "floor.echo_cpu_us") or {}
    floor_txt = f"echo {fmt(echo_parts.get('ping'), 0)} + {fmt(echo_parts.get('pong'), 0)} = {fmt(echo_cpu, 0)}"
    for run in ("lockstep", "realtime"):
        cpu = _get(record, f"{run}.cpu_us_per_step")
        total = None if not isinstance(cpu, Mapping) else cpu.get("total")
        rows.append((f"{run} CPU per step, bridge / controller / injector / recorder = total [µs]",
                     f"{_nodes_text(cpu)} = {fmt(total, 0)}", floor_txt + " per round trip",
                     f"{fmt(None if not echo_cpu or total is None else total / echo_cpu, 2)}x"))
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
                 f"{fmt(_get(record, 'floor.wakeup_latency_us.p99'))} / {fmt(_get(record, 'floor.wakeup_latency_us.max'))}"
                 f", {_get(record, 'floor.stalls_over_20ms')}", ""))
    rd = _get(record, "realtime_default")
    if isinstance(rd, Mapping) and not rd.get("skipped"):
        rows.append((f"realtime, default scheduling, {fmt(rd.get('duration_s'))} s: success / FCI errors",
                     f"{fmt(rd.get('success_rate'), 4)} / {rd.get('violations')}",
                     f"{fmt(_get(record, 'floor.echo_on_time'), 4)} (echo on time)", ""))
    fp = _get(record, "fci_peer")
    if isinstance(fp, Mapping) and not fp.get("skipped"):
        rtt = fp.get("rtt_us") or {}
        rows.append((f"fci_peer {fmt(fp.get('duration_s'))} s: answered in cycle / success / lost / FCI errors",
                     f"{fmt(fp.get('answered_in_cycle'), 4)} / {fmt(fp.get('success_rate'), 4)} / {fp.get('lost')} / "
                     f"{fp.get('violations')}", f"{fmt(_get(record, 'floor.echo_on_time'), 4)} (echo on time)", ""))
        rows.append(("fci_peer round trip p50 / p99 / max [µs], franka-sim pace",
                     f"{fmt(rtt.get('p50'))} / {fmt(rtt.get('p99'))} / {fmt(rtt.get('max'))}, "
                     f"{fmt(fp.get('server_pace'), 3)} of {fmt(fp.get('server_pace_asked'), 2)}", "", ""))
    elif isinstance(fp, Mapping):
        rows.append(("fci_peer", f"skipped: {fp.get('skipped')}", "", ""))
    mr = _get(record, "make_run")
    if isinstance(mr, Mapping):
        rows.append(("make run: wall / after the last step [s]",
                     f"{fmt(mr.get('wall_s'))} / {fmt(mr.get('after_last_step_s'))}", "", ""))
    return rows


# -- reading a record -------------------------------------------------------------------------------

def first_of(d: Mapping, *paths, default=None):
    for p in paths:
        v = _get(d, p)
        if v is not None:
            return v
    return default


def under_fifo(scheduling: Mapping | None, nodes: Sequence[str] = ("bridge", "controller")) -> bool | None:
    """True when every one of ``nodes`` ran at SCHED_FIFO (main thread), False when one did not, None
    when not recorded."""
    if not isinstance(scheduling, Mapping):
        return None
    got = [scheduling.get(n) for n in nodes]
    if any(not isinstance(g, Mapping) for g in got):
        return None
    return all(g.get("policy") == "SCHED_FIFO" for g in got)
