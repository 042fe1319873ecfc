"""``adbsmc bench``'s hardware path: fci_bridge and the controller against franka-sim (libfranka's protocol,
in its own network namespace), and its record block. docs/speed.md.
"""
from __future__ import annotations

import json
import os
from collections.abc import Mapping


from adbsmc_ros.bench.probes import RT_PRIORITIES, RT_TIME_LIMIT_S
from adbsmc_ros.bench.targets import first_of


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
    cycles = first_of(s, "cycles", "fci.cycles")
    answered = first_of(s, "answered_in_cycle", "fci.answered_in_cycle")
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
