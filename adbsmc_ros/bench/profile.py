"""``adbsmc bench``'s ``profile`` stage: py-spy on every node of the lockstep graph, and its table.
docs/speed.md.
"""
from __future__ import annotations

import json
import os
from collections.abc import Mapping


from adbsmc_ros.bench.probes import GraphMonitor, graph_accounting
from adbsmc_ros.bench.targets import GRAPH_NODES, fmt


# -- a profile of every node's cycle ------------------------------------------------------------------

def _pyspy() -> str | None:
    import shutil
    import sys

    exe = os.path.join(os.path.dirname(sys.executable), "py-spy")
    return exe if os.path.exists(exe) else shutil.which("py-spy")


class _Profiler(GraphMonitor):
    """:class:`GraphMonitor` that also attaches ``py-spy record --native --format raw`` to every node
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
    lines = [f"lockstep graph under py-spy ({prof.get('rate_hz')} Hz, --native): {fmt(prof.get('steps_per_second'))} "
             f"steps/s, {prof.get('steps')} steps; per-step figures from the {prof.get('per_step_from')}", ""]
    for name, n in (prof.get("nodes") or {}).items():
        idle = n.get("idle_fraction")
        lines.append(f"### {name}: {fmt(n.get('cpu_us_per_step'))} µs CPU and {fmt(n.get('wakeups_per_step'), 2)} "
                     f"wake-ups per step ({n.get('active_samples')} active of {n.get('samples')} py-spy samples of the "
                     f"main thread{'' if idle is None else f', {100 * idle:.0f} % waiting'})")
        lines.append("")
        lines.append("| thread | CPU µs / step | wake-ups / step | threads |")
        lines.append("|---|---:|---:|---:|")
        for tname, v in sorted((n.get("threads") or {}).items(), key=lambda kv: -kv[1]["cpu_us"]):
            if tname != "_all" and (v["cpu_us"] > 0 or v["wakeups"] >= 0.01):
                lines.append(f"| {tname} | {fmt(v['cpu_us'])} | {fmt(v['wakeups'], 2)} | {v['threads']} |")
        for kind, title in (("self", "where the thread was (leaf frame)"), ("inclusive", "on the stack")):
            lines.append("")
            lines.append(f"| {title} | share of samples | ≈ µs / step (of the main thread's CPU) |")
            lines.append("|---|---:|---:|")
            for label, frac, us in n.get(kind) or []:
                short = label if len(label) <= 100 else label[:60] + "…" + label[-39:]  # C++ templates
                lines.append(f"| `{short}` | {100 * frac:.1f} % | {fmt(us)} |")
        lines.append("")
    return "\n".join(lines) + "\n"
