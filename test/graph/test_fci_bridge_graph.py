"""fci_bridge against franka-sim (the libfranka network protocol over a MuJoCo FR3), real ROS 2 graphs.

Every process runs inside franka-sim's private network namespace (:mod:`adbsmc_ros.graph.
franka_sim_peer`): pylibfranka talks to 127.0.0.1:1337 there, DDS runs on that loopback. franka-sim
runs below real time on this machine (0.6–0.95×) and stalls now and then, so nothing here judges a
wall-clock rate: robot time (the stamps, franka's ``state.time``) and the motion are judged.

* the ADBSMC controller node (config/fr3.yaml: the FR3 model) closes the loop through fci_bridge for
  4 s of robot time on the smooth reference and tracks it;
* the paper's joint_step and impact, through the controller's virtual-disturbance input;
* controller killed mid-run → the bridge ramps its torque to 0 at the rate bound and reports the
  command timeout; a stalled bridge (SIGSTOP, with the simulator's communication checks enforced) →
  ``communication_constraints_violation`` on /diagnostics; the recovery service resumes the loop;
* a NaN and a wrong-size command never reach the simulator.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time

import numpy as np
import pytest

from helpers.fci_graph import COMMAND_TIMEOUT, peer_graph, start_bridge, start_controller
from helpers.paths import HELPERS


PROBE = os.path.join(HELPERS, "fci_probe.py")
FR3_START = [0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397]  # home: the peer starts the arm there (config/fr3.yaml reference.q0)
from helpers.fci_graph import DT  # noqa: E402  (the robot cycle, once)
RATE_STEP = 0.95  # N·m per 1 ms cycle: fci_bridge's default tau_rate_max (950 N·m/s) × dt
#: N·m: the bridge bounds each step from the robot's tau_J_d, which the FCI wire carries as float32
#: (relative precision 6e-8; |τ| ≤ 87 N·m → 5e-6)
RATE_TOL = 1e-5
#: rad: tracking bound on joints 1-2 (amplitude 0.2 rad, peak speed 0.31 rad/s) after the 1 s ramp-in.
#: 5 % of the amplitude: a loop that follows the sinusoid. Judged on robot time; a controller that
#: does not track (or a bridge that drops commands) leaves errors of the order of the amplitude.
TRACK_BOUND = 0.01
#: rad: the other joints hold the start pose within this
HOLD_BOUND = 0.01
def _start_probe(g, out):
    g.start("probe", [sys.executable, PROBE, "record", os.fspath(out)], expect_exit=False)
    g.wait_for_output("probe", "recording", timeout=30)


def _wait_robot_time(g, peer, seconds, name="clock_wait"):
    """Block until the bridge's /clock (robot time) advanced ``seconds``; the wall timeout only guards a hang."""
    g.start(name, [*peer.netns_prefix, sys.executable, PROBE, "wait_clock", repr(float(seconds))])
    assert g.wait(name, timeout=60 + 40 * seconds) == 0


def _load(path):
    with open(path) as fh:
        d = json.load(fh)
    st = d["state"]
    out = {
        "t": np.array([s[0] for s in st]),
        "q": np.array([s[2] for s in st], dtype=float),
        "tau": np.array([s[4] for s in st], dtype=float),
        "ref_t": np.array([r[0] for r in d["reference"]]),
        "ref_q": np.array([r[1] for r in d["reference"]], dtype=float),
        # the bridge's own status only (the controller publishes its own status on /diagnostics too)
        "diag": [s for s in d["diagnostics"] if s.get("name") == "fci_bridge: FCI"],
        "w_t": np.array([w[0] for w in d["written"]]),
        "w": np.array([w[1] for w in d["written"]], dtype=float),
        "internals": d["internals"],
        "raw": d,
    }
    return out


def _tracking(rec, t_from, t_to=np.inf):
    """max |q − q_d| per joint over reference stamps in [t_from, t_to] (q at the same stamp)."""
    idx = {round(t, 6): i for i, t in enumerate(rec["t"])}
    rows = [(i, idx[round(t, 6)]) for i, t in enumerate(rec["ref_t"]) if round(t, 6) in idx]
    t0 = rec["ref_t"][0]
    sel = [(i, j) for i, j in rows if t_from <= rec["ref_t"][i] - t0 <= t_to]
    assert len(sel) > 100, f"only {len(sel)} answered states in [{t_from}, {t_to}] s"
    e = np.array([rec["q"][j] - rec["ref_q"][i] for i, j in sel])
    return np.abs(e).max(axis=0), e, sel


def _run_loop(tmp_path, peer, tag, duration, injector=None, ctrl_extra=None):
    tmp = tmp_path / tag
    with peer_graph(tmp_path, peer, tag) as g:
        _start_probe(g, tmp / "rec.json")
        # controller and injector first, so that both start their clocks on the bridge's first states
        start_controller(g, **(ctrl_extra or {}))
        if injector is not None:
            g.start_node("injector", "adbsmc_ros.nodes.injector_node", params=injector, expect_exit=False)
            g.wait_for_output("injector", "ready:", timeout=60)
        g.wait_for_output("controller", "ready:", timeout=60)
        start_bridge(g, tmp, duration=duration, command_timeout=COMMAND_TIMEOUT,
                      wait_for_subscribers=2 if injector is None else 3)
        g.wait("bridge", timeout=240)
        g.stop("controller")
        if injector is not None:
            g.stop("injector")
        g.stop("probe")
        summary = json.loads((tmp / "bridge.json").read_text())
        ctrl_log = g.nodes["controller"].output()
    return _load(tmp / "rec.json"), summary, ctrl_log


def test_fci_bridge_closed_loop_tracks_smooth_reference(tmp_path, franka_sim):
    duration = 4.0  # s of robot time: the 1 s ramp-in and 3/4 of the 4 s period
    rec, summary, log = _run_loop(tmp_path, franka_sim, "smooth", duration)
    assert summary["control_exceptions"] == 0, summary
    assert summary["commands_nonfinite"] == 0 and summary["nonfinite_written"] == 0
    # robot time: the bridge ran `duration` of it, one state per cycle, every cycle answered in time or
    # within the command timeout (never reached: the torque was the controller's all along)
    assert summary["robot_time"] - summary["robot_time_start"] >= duration
    assert summary["command_timeouts"] == 0, summary
    # the probe's states (best effort: it may lose some under load; what it has is judged): the bridge's, in order
    assert 0 < len(rec["t"]) <= summary["states_published"] and np.all(np.diff(rec["t"]) > 0)
    err_max, e, sel = _tracking(rec, 1.0)
    assert np.all(err_max[:2] < TRACK_BOUND), f"joints 1-2 max |e| {err_max[:2]} rad (bound {TRACK_BOUND})"
    assert np.all(err_max[2:] < HOLD_BOUND), f"joints 3-7 max |e| {err_max[2:]} rad (bound {HOLD_BOUND})"
    # motion success: joints 1-2 really swung (the reference spans > 0.3 rad after the ramp)
    q = np.array([rec["q"][j] for _, j in sel])
    assert np.ptp(q[:, 0]) > 0.3 and np.ptp(q[:, 1]) > 0.3, np.ptp(q, axis=0)
    # every written torque respects the rate bound (per robot cycle; the probe may miss some)
    dtau = np.abs(np.diff(rec["w"], axis=0)) / np.maximum(np.round(np.diff(rec["w_t"]) / DT), 1)[:, None]
    assert dtau.max() <= RATE_STEP + RATE_TOL, dtau.max()
    print(f"\nFR3 via fci_bridge, ADBSMC, {duration} s robot time: max |e| = {np.round(err_max, 5).tolist()} rad, "
          f"RMSE j1-2 = {np.sqrt(np.mean(e[:, :2] ** 2)):.2e} rad, success rate {summary['control_command_success_rate']}, "
          f"wall {summary['wall_s']:.1f} s")


def _internals(rec, key):
    """(stamps, values[:, i]) of the labelled internals ``key[i]``."""
    items = rec["internals"]
    assert items, "no internals recorded"
    names = items[0][1]
    idx = [i for i, nm in enumerate(names) if nm.startswith(key + "[")]
    t = np.array([it[0] for it in items])
    v = np.array([[it[2][i] for i in idx] for it in items], dtype=float)
    return t, v


STEP_T_ON = 1.5  # s: the scenarios' 3.1 s moved earlier to keep the run short (controller time base)


@pytest.mark.parametrize("scenario", ["joint_step", "impact"])
def test_fci_bridge_paper_disturbances_through_virtual_input(tmp_path, franka_sim, scenario):
    """The paper's disturbances on the FR3, added by the controller (its virtual-disturbance input, as
    on hardware): ADBSMC keeps tracking and its observer takes the joint step up."""
    injector = {"scenario": scenario, "target": "controller", "use_sim_time": True, "robot": "fr3",
                "joint_names": [f"fr3_joint{i}" for i in range(1, 8)], "random_std": [0.0] * 7}
    if scenario == "joint_step":
        injector["step_t_on"] = STEP_T_ON
    else:
        injector.update({"impact_t_on": STEP_T_ON, "impact_body": "fr3_link8"})
    duration = 3.0
    rec, summary, _ = _run_loop(tmp_path, franka_sim, scenario, duration, injector=injector)
    assert summary["control_exceptions"] == 0, summary
    err_max, e, _ = _tracking(rec, 1.0)
    assert np.all(err_max < TRACK_BOUND), f"max |e| {err_max} rad under {scenario} (bound {TRACK_BOUND})"
    t_int, tau_v = _internals(rec, "tau_virtual")
    # the injector's clock starts at its own first state, the controller's at its: they differ by the
    # start-up skew of the two processes (robot time); take the onset from the data, bounded by it
    k_on = int(np.argmax(np.any(tau_v != 0.0, axis=1)))
    t_on = t_int[k_on] - rec["ref_t"][0]
    # (the skew is the two nodes' start-up, up to ~0.6 s of robot time seen under load: not judged)
    assert 0.0 < t_on < duration - 0.5, f"disturbance onset at {t_on:.3f} s (controller time)"
    t_rel = t_int - t_int[k_on] + STEP_T_ON  # onset at STEP_T_ON
    if scenario == "joint_step":
        on = t_rel >= STEP_T_ON
        before = t_rel < STEP_T_ON
        assert on.sum() > 100 and before.sum() > 100
        # the controller added exactly the scenario's 2 N·m on joints 1-2 (random part off)
        np.testing.assert_array_equal(tau_v[on][:, :2], 2.0)
        np.testing.assert_array_equal(tau_v[before], 0.0)
        # the observer takes it up: ξ̂ of joints 1-2 rises by the step (the virtual torque is unknown to
        # it, like a real one). Settled 0.15 s after the step (observer bandwidth ≥ 25 rad/s: ≥ 3.75
        # time constants, 98 %); short windows on either side, because ξ̂ also carries the friction and
        # inertia errors, which change along the trajectory; tolerance 0.3 N·m for those.
        _, xi = _internals(rec, "xi_hat")
        pre = xi[(t_rel > STEP_T_ON - 0.1) & before].mean(axis=0)
        post = xi[(t_rel > STEP_T_ON + 0.15) & (t_rel < STEP_T_ON + 0.25)].mean(axis=0)
        np.testing.assert_allclose(post[:2] - pre[:2], 2.0, atol=0.3, err_msg="ξ̂ did not take up the step")
    else:
        # the 10 N, 50 ms half-sine pulse on the flange, mapped with Jᵀ(q): peak = |Jᵀ F| at the pulse's
        # middle, computed here independently with the FR3 model at the recorded q
        from adbsmc_ros.core.robots import robot_model, robot_spec

        pulse = (t_rel >= STEP_T_ON) & (t_rel < STEP_T_ON + 0.05)
        assert pulse.sum() > 10
        np.testing.assert_array_equal(tau_v[(t_rel < STEP_T_ON) | (t_rel > STEP_T_ON + 0.051)], 0.0)
        k = int(np.argmax(np.linalg.norm(tau_v, axis=1)))
        j = int(np.argmin(np.abs(rec["t"] - t_int[k])))
        model = robot_model(robot_spec("fr3"))
        J = model.frame_jacobian("fr3_link8", rec["q"][j])
        F = 10.0 * np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
        peak = J[:3].T @ F
        # direction: Jᵀ F at the recorded q (q moves < 1e-3 rad over the pulse); magnitude: the largest
        # recorded sample of the half-sine, at most its peak and within 10 % of it (the probe may
        # miss a few samples under load; sin(π/2 ± 0.2 rad) = 0.98)
        cos = float(tau_v[k] @ peak / (np.linalg.norm(tau_v[k]) * np.linalg.norm(peak)))
        ratio = float(np.linalg.norm(tau_v[k]) / np.linalg.norm(peak))
        assert cos > 0.999, cos
        assert 0.9 <= ratio <= 1.0 + 1e-3, ratio


def test_fci_bridge_controller_killed_ramp_comm_violation_recovery(tmp_path, franka_sim):
    """Controller SIGKILLed → the bridge ramps its torque to 0 at the rate bound and reports the
    command timeout; the bridge stalled (SIGSTOP 150 ms, franka-sim's communication checks enforced
    from just before: the 20-lost-cycle abort) → ``communication_constraints_violation`` on
    /diagnostics; ~/error_recovery → torque control again and a new controller converges."""
    from helpers.constants import PEER_REAL_TIME_FACTOR as rtf

    tmp = tmp_path / "kill"
    tmp.mkdir()
    peer = franka_sim
    with peer_graph(tmp_path, peer, "kill") as g:
        _start_probe(g, tmp / "rec.json")
        start_bridge(g, tmp, command_timeout=0.05)
        start_controller(g)
        g.wait_for_output("controller", "first state answered", timeout=60)
        _wait_robot_time(g, peer, 0.5, "clock_wait1")  # mid ramp-in, the arm still near home
        g.signal("controller", signal.SIGKILL)
        g.forget_failure("controller")
        _wait_robot_time(g, peer, 0.5, "clock_wait2")  # the ramp takes milliseconds; the bridge then holds 0
        bridge = g.nodes["bridge"]
        peer.enforce_comm_constraints_now(True)  # this session only (enforcing from the start would let
        # a load stall of the bridge abort the motion before the kill)
        # the FCI client stalls: nominally 150 cycles without a command (20 abort the motion). How many
        # cycles franka-sim runs in a stall of wall time depends on the load: stall again, twice as long,
        # until the bridge reports the abort (judged after 0.1 s of robot time, by the bridge's own log)
        for attempt in range(5):
            os.kill(bridge.pid, signal.SIGSTOP)
            time.sleep(0.15 / rtf * 2 ** attempt)
            os.kill(bridge.pid, signal.SIGCONT)
            _wait_robot_time(g, peer, 0.1, f"clock_wait_stall{attempt}")
            if "torque control aborted" in bridge.output():
                break
        assert "torque control aborted" in bridge.output(), "5 stalls of the bridge never aborted the motion"
        peer.enforce_comm_constraints_now(False)
        _wait_robot_time(g, peer, 0.1, "clock_wait_aborted")  # the states keep coming in Reflex
        out = g.start("call", [*peer.netns_prefix, sys.executable, PROBE, "call", "/fci_bridge/error_recovery"])
        assert g.wait("call", timeout=60) == 0
        answer = json.loads(out.output().strip().splitlines()[-1])
        assert answer["success"], answer
        assert "communication_constraints_violation" in answer["message"], answer
        start_controller(g, name="controller2")
        g.wait_for_output("controller2", "first state answered", timeout=60)
        _wait_robot_time(g, peer, 3.0, "clock_wait3")  # 3 s of robot time under controller2, whatever the load
        g.stop("controller2")
        g.stop("bridge")
        g.stop("probe")
        summary = json.loads((tmp / "bridge.json").read_text())
    rec = _load(tmp / "rec.json")
    # the bridge's statuses (the controllers publish theirs on /diagnostics too, without robot time)
    diag = [d for d in rec["diag"] if d["name"].startswith("fci_bridge")]
    assert diag, "no fci_bridge status on /diagnostics"
    t, tau = rec["w_t"], rec["w"]  # the torques fci_bridge wrote, stamped with the state they answer
    # -- the ramp: find the timeout report, then check every step of the written torque around it
    timeouts = [d for d in diag if d.get("command_timeout_active") == "True"]
    assert timeouts, "the command timeout was never reported on /diagnostics"
    t_to = float(timeouts[0]["robot_time"])
    viol = [d for d in diag if "communication_constraints_violation" in d.get("current_errors", "")]
    assert viol, "communication_constraints_violation never reported on /diagnostics"
    t_viol = float(viol[0]["robot_time"])
    assert t_to < t_viol
    assert viol[0]["robot_mode"] == "Reflex", viol[0]
    win = (t > t_to - 0.2) & (t < t_viol - 0.05)
    steps = np.maximum(np.round(np.diff(t[win]) / DT), 1)[:, None]
    assert np.all(np.abs(np.diff(tau[win], axis=0)) <= RATE_STEP * steps + RATE_TOL), "ramp faster than the rate bound"
    # at zero at most (timeout + |τ|max / rate) after the last command; then exactly 0 until the stall
    tau_before = np.abs(tau[(t > t_to - 0.2) & (t < t_to - 0.05)]).max()
    zero_by = t_to + tau_before / (RATE_STEP / DT) + 0.01
    held = (t > zero_by) & (t < t_viol - 0.05)
    assert held.sum() > 100 and np.all(tau[held] == 0.0), "the torque did not ramp to exactly 0"
    # -- recovery: torque control again, new commands accepted, the new controller tracks
    assert summary["recoveries"] == 1 and summary["control_exceptions"] >= 1, summary
    after = [d for d in diag if float(d["robot_time"]) > t_viol and d["recoveries"] == "1"]
    assert any(d["robot_mode"] == "Move" and d["current_errors"] == "" for d in after), after[-3:]
    accepted = [int(d["commands_accepted"]) for d in after]
    assert accepted[-1] > accepted[0] + 500, accepted
    # controller2's reference restarts at its first state: judge its last second
    idx = {round(x, 6): i for i, x in enumerate(rec["t"])}  # rows of the states (q), by stamp
    ref = [(rt, rq) for rt, rq in zip(rec["ref_t"], rec["ref_q"]) if rt > t_viol]
    t2 = ref[0][0]
    # it starts where the arm coasted to after the ramp (zero torque, little friction: ~0.2 rad off,
    # warned about) and pulls it onto its reference: the error shrinks (judged on joints 1-2, 0.1 s
    # windows at both ends of its ≥ 3 s of robot time)
    pairs = [(rt - t2, rec["q"][idx[round(rt, 6)]] - rq) for rt, rq in ref if round(rt, 6) in idx]
    t_end = pairs[-1][0]
    assert t_end > 2.5, t_end  # the 3 s waited in robot time (the record probe may miss a few last samples)
    e_start = np.abs(np.array([e for tt, e in pairs if tt < 0.1])).max(axis=0)
    e_end = np.abs(np.array([e for tt, e in pairs if tt > t_end - 0.1])).max(axis=0)
    assert np.all(e_end[:2] < e_start[:2] / 4), f"after recovery |e| {e_start[:2]} -> {e_end[:2]} rad"

def test_fci_bridge_nan_and_wrong_size_never_reach_the_robot(tmp_path, franka_sim):
    tmp = tmp_path / "bad"
    with peer_graph(tmp_path, franka_sim, "bad") as g:
        _start_probe(g, tmp / "rec.json")
        start_bridge(g, tmp, command_timeout=5.0)
        for tag, values in (("nan", "[NaN, 0, 0, 0, 0, 0, 0]"), ("inf", "[0, 0, Infinity, 0, 0, 0, 0]"),
                            ("short", "[0.1, 0.2, 0.3]"), ("long", "[0.1, 0, 0, 0, 0, 0, 0, 0]")):
            g.start(tag, [*franka_sim.netns_prefix, sys.executable, PROBE, "publish", "/effort_controller/commands",
                          values, "20"])
            assert g.wait(tag, timeout=60) == 0
        g.start("good", [*franka_sim.netns_prefix, sys.executable, PROBE, "publish", "/effort_controller/commands",
                         "[0.5, 0, 0, 0, 0, 0, 0]", "5"])
        assert g.wait("good", timeout=60) == 0
        _wait_robot_time(g, peer=franka_sim, seconds=0.2)  # 200 robot cycles written with what was accepted
        g.stop("bridge")
        g.stop("probe")
        summary = json.loads((tmp / "bridge.json").read_text())
    rec = _load(tmp / "rec.json")
    # rejected and counted (best effort: nearly all of the 40 + 40 arrive on loopback; at least one each)
    assert summary["commands_nonfinite"] >= 1 and summary["commands_wrong_size"] >= 1, summary
    assert summary["commands_nonfinite"] + summary["commands_wrong_size"] + summary["commands_accepted"] \
        == summary["commands_received"]
    assert summary["nonfinite_written"] == 0 and summary["control_exceptions"] == 0, summary
    tau = rec["tau"]
    assert np.all(np.isfinite(tau)), "a non-finite torque reached the robot"
    # the robot saw only 0 until the valid command, then its 0.5 N·m on joint 1 (rate-limited)
    first = int(np.argmax(tau[:, 0] != 0.0))
    assert tau[:, 0].max() == 0.5 and np.all(tau[:first] == 0.0) and np.all(tau[:, 1:] == 0.0)
    assert summary["max_abs_torque_written"] == 0.5
