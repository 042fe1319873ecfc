"""Reading a run for the report pages: the bag (through :mod:`~adbsmc_ros.report.bags`), run.json,
bridge.json, the scenario's events, the disturbance shown, the robot's limits, the provenance. docs/report.md.
"""
from __future__ import annotations

import functools
import json
import os
import subprocess
from dataclasses import dataclass, field

import numpy as np

from adbsmc_ros.core.controllers import LABELS
from adbsmc_ros.core.results import RunResult

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DIAG_COUNTERS = ("misses_timeout", "fci.lost", "fci.consecutive_misses", "commands_stale", "bridge_overruns",
                 "disturbance_timeouts")


# -- reading a run ----------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def git_revision(path: str = REPO) -> str:
    """``<commit>`` (``+dirty`` when the work tree has changes) of the checkout at ``path``, or 'unknown'."""
    try:
        rev = subprocess.run(["git", "-C", path, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", path, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    return v


def run_provenance(setup, scenario, controller: str) -> dict:
    """What ``adbsmc run`` adds to run.json for the report's provenance: git revision, the scenario's
    seed and parameters, the controller's gains as the node loads them."""
    return {"git_revision": git_revision(), "seed": int(scenario.params.seed),
            "scenario_params": plain(scenario.params.to_plain()),
            "gains": plain(setup.gains.get(controller, {})), "observer_rule": setup.observer_rule
            if controller == "adbsmc" else None}


@dataclass
class RunView:
    """One run as the page shows it: the RunResult and what else the bag and its folder tell."""

    result: RunResult
    label: str
    settle_from: float
    meta: dict = field(default_factory=dict)          # run.json
    bridge: dict = field(default_factory=dict)        # bridge.json
    golden: dict = field(default_factory=dict)        # provenance.json (golden set)
    diagnostics: dict = field(default_factory=dict)   # {"fci": [...], "controller": [...]}
    disturbance: dict = field(default_factory=dict)   # {"tau": (N, n), "force": (N, 3), "source": str}
    events: list = field(default_factory=list)        # [{"t", "t_end", "label"}]
    tau_max: tuple = ()
    tau_rate_max: float = float("nan")
    video: str | None = None


def _stamp_ns(st) -> int:
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def read_json(path: str) -> dict:
    if os.path.isfile(path):
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    return {}


def _diagnostics(msgs, first_ns: int) -> dict:
    """/diagnostics → per status kind a list of {t, level, message, values}."""
    out = {"fci": [], "controller": [], "other": []}
    for m in msgs:
        t = (_stamp_ns(m.header.stamp) - first_ns) * 1e-9
        for s in m.status:
            level = int(s.level[0] if isinstance(s.level, (bytes, bytearray)) else s.level)
            entry = {"t": t, "level": level, "name": s.name, "message": s.message,
                     "values": {kv.key: kv.value for kv in s.values}}
            kind = "fci" if "FCI" in s.name or "robot_mode" in entry["values"] else (
                "controller" if "controller" in s.name else "other")
            out[kind].append(entry)
    return out


def robot_limits(joint_names):
    from adbsmc_ros.core.robots import robot_spec

    name = "fr3" if str(joint_names[0]).startswith("fr3") else "panda"
    spec = robot_spec(name)
    return tuple(spec.tau_max), float(spec.tau_rate_max), name


def scenario_of(name: str, meta: dict):
    from adbsmc_ros.core.scenarios import SCENARIOS, load_scenario

    if name not in SCENARIOS:
        return None
    overrides = {}
    if meta.get("seed") is not None:
        overrides["seed"] = int(meta["seed"])
    try:
        scen = load_scenario(name, overrides=overrides)
    except Exception:  # noqa: BLE001 - a changed scenario file: no recomputation, no events
        return None
    return scen


def events_of(scen, force, t) -> list:
    """The scenario's events (its parameters give the start); an impact's band is the span over which
    the bag's wrench is non-zero when the bag has it, else the scenario's pulse."""
    ev = []
    span = None
    if force is not None and np.any(force != 0.0):
        on = np.nonzero(np.any(force != 0.0, axis=1))[0]
        dt = float(t[1] - t[0]) if t.size > 1 else 0.0
        span = (float(t[on[0]]), float(t[on[-1]] + dt), float(np.linalg.norm(force, axis=1).max()))
    p = scen.params if scen is not None else None
    if scen is not None and scen.name == "joint_step":
        ev.append({"t": float(p.step_t_on), "t_end": None,
                   "label": f"joint step {', '.join(f'{v:g}' for v in p.step_torque if v)} N·m"})
    elif scen is not None and scen.name == "impact":
        t_end = span[1] if span else float(p.impact_t_on + p.impact_duration)
        peak = span[2] if span else p.impact_force
        ev.append({"t": float(p.impact_t_on), "t_end": t_end, "label": f"impact {peak:.3g} N"})
    elif span:
        ev.append({"t": span[0], "t_end": span[1], "label": f"force {span[2]:.3g} N"})
    return [e for e in ev if t.size and t[0] <= e["t"] <= t[-1]]


def disturbance_of(data: dict, result: RunResult, scen, topics: dict) -> dict:
    """The injected disturbance per sample: joint torque [N·m] and force on the wrench body [N], from
    the bag when it has the injector's topics, else recomputed from the scenario (labelled)."""
    t, names = result.t, result.joint_names
    n_s, n = t.size, len(names)
    dt = float(result.info.get("control_dt") or 0.001)
    first = int(result.info.get("first_stamp_ns", 0))
    dt_ns = int(round(dt * 1e9))
    index = {int(round((first + int(round(x * 1e9))) / dt_ns)) & 0xFFFFFFFF: i for i, x in enumerate(t)}
    out = {}
    tmsgs = data.get(topics["disturbance_torque"]) or []
    if tmsgs:
        tau = np.full((n_s, n), np.nan)
        for m in tmsgs:
            dims = m.layout.dim
            if len(dims) and dims[0].label == "step":
                i = index.get(int(m.layout.data_offset))
                v = np.asarray(m.data, dtype=float)
                if i is not None and v.size == n:
                    tau[i] = v
        out["tau"] = tau
    wmsgs = data.get(topics["disturbance_wrench"]) or []
    if tmsgs or wmsgs:
        force = np.zeros((n_s, 3))
        body = ""
        stamps = np.array([_stamp_ns(m.header.stamp) for m in wmsgs], dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        ts = first + np.round(t * 1e9).astype(np.int64)
        for j in order:  # held until replaced
            m = wmsgs[j]
            f = np.array([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z], float)
            force[ts >= stamps[j]] = f
            body = body or m.header.frame_id
        out["force"] = force
        out["body"] = body
        out["source"] = "the bag (" + ", ".join(x for x, ok in ((topics["disturbance_torque"], tmsgs),
                                                                (topics["disturbance_wrench"], wmsgs)) if ok) + ")"
        return out
    if scen is None:
        return {}
    scen.reset()
    tau = np.array([scen.joint_torque(float(x), result.q[i], result.dq[i]) for i, x in enumerate(t)])
    force = np.zeros((n_s, 3))
    body = ""
    for i, x in enumerate(t):
        w = scen.wrench(float(x))
        if w is not None:
            body, force[i] = w[0], w[1]
    return {"tau": tau, "force": force, "body": body,
            "source": f"recomputed from today's config/scenarios.yaml '{scen.name}' (not in the bag)"}


def load_run_view(bag: str, label: str | None = None, settle_from: float | None = None, controller=None,
                  scenario=None, result: RunResult | None = None, **topics) -> RunView:
    """Read ``bag`` (:func:`~adbsmc_ros.report.bags.read_run`, topic options as there) and the
    rest the page shows: /diagnostics, the injector's topics, run.json, bridge.json, provenance.json,
    a ``video.mp4`` beside the bag. ``result``: the bag's RunResult when already read (not read again)."""
    from adbsmc_ros.report.bags import DEFAULTS, read_run, read_topics

    kw = {k: topics.get(k, DEFAULTS[k]) for k in DEFAULTS}
    result = result if result is not None else read_run(bag, controller, scenario, **kw)
    folder = os.path.dirname(os.path.abspath(bag).rstrip("/"))
    meta = read_json(os.path.join(folder, "run.json"))
    extra_topics = {"diagnostics": topics.get("diagnostics_topic", "/diagnostics"),
                    "disturbance_torque": topics.get("disturbance_torque_topic", "/mujoco_bridge/disturbance_torque"),
                    "disturbance_wrench": topics.get("disturbance_wrench_topic", "/mujoco_bridge/disturbance_wrench")}
    data = read_topics(bag, [v for v in extra_topics.values() if v])
    first = int(result.info.get("first_stamp_ns", 0))
    scen = scenario_of(result.scenario, meta)
    dist = disturbance_of(data, result, scen, extra_topics)
    settle = settle_from if settle_from is not None else float(meta.get("settle_from", 0.0))
    if not result.t.size or not result.t[-1] > settle:
        settle = 0.0
    tau_max, rate, _robot = robot_limits(result.joint_names)
    video = os.path.join(folder, "video.mp4")
    return RunView(result=result, label=label or _default_label(result, bag), settle_from=settle, meta=meta,
                   bridge=read_json(os.path.join(folder, "bridge.json")),
                   golden=read_json(os.path.join(folder, "provenance.json")),
                   diagnostics=_diagnostics(data.get(extra_topics["diagnostics"]) or [], first),
                   disturbance=dist, events=events_of(scen, dist.get("force") if dist.get("source", "").startswith("the bag")
                                                     else None, result.t),
                   tau_max=tau_max, tau_rate_max=rate, video=video if os.path.isfile(video) else None)


def _default_label(result: RunResult, bag: str) -> str:
    return f"{LABELS.get(result.controller, result.controller)}, {result.scenario}"
