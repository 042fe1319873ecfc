"""Faults on real rclpy graphs (subprocesses, private domains): isolation of concurrent runs, and what
the controller, bridge and injector do when one of them freezes or dies, or when the states stop.

Every verdict is judged by events — the nodes' own counters in /diagnostics, step tags, the answers to
the states a test sends — never by a sleep or a wall-clock window: a wait ends on the event that proves
the state it needs, and its timeout (minutes, :data:`TIMEOUT`) only bounds it, failing with a message
that names what it waited for. Nothing here asserts a wall-clock rate."""
from __future__ import annotations

import array
import contextlib
import json
import signal
import threading
import time

import numpy as np
import pytest

from adbsmc_ros.core.models import PANDA_ARM_JOINTS
from adbsmc_ros.graph.supervisor import Graph

#: bound of every wait [s]: generous for a loaded 2-core machine; a wait that ends in time decides nothing
TIMEOUT = 120.0
CONTROLLER = "adbsmc_ros.nodes.controller_node"
CONTROL_STATUS = "adbsmc_controller: control loop"
BRIDGE_STATUS = "mujoco_bridge: FCI"
PANDA = list(PANDA_ARM_JOINTS)
HOME = [0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397]


def test_two_adbsmc_runs_at_once_never_see_each_other(tmp_path):
    """Two `adbsmc run`s at the same time (two threads, each its own Graph): each bag holds exactly its
    own steps, each bridge received exactly one command per step — a shared domain would double both."""
    from adbsmc_ros.graph.run import run_graph

    results, errors = {}, []

    def one(key, controller):
        try:
            results[key] = run_graph(controller, "joint_step", 0.2, "lockstep", str(tmp_path / key), log=None,
                                     plots_on=False)
        except BaseException as exc:  # reported below, with the run's name
            errors.append((key, exc))

    threads = [threading.Thread(target=one, args=("a", "adbsmc")), threading.Thread(target=one, args=("b", "ctpd"))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=2 * TIMEOUT)
    assert not [t.name for t in threads if t.is_alive()], f"a run did not end within {2 * TIMEOUT:.0f} s"
    assert not errors, errors
    steps = round(0.2 / 0.001)
    domains = set()
    for key in ("a", "b"):
        res = results[key]
        assert res.info["complete"], (key, res.info["problems"])
        summary = json.load(open(tmp_path / key / "bridge.json", encoding="utf-8"))
        assert summary["steps"] == steps and res.t.size == steps
        # one command per step; the only extras are the controller's repeated answers to state 0, which
        # the bridge republishes while discovery settles — another run's controller would add ~steps more
        assert summary["commands_used"] == steps, (key, summary)
        assert summary["commands_received"] <= steps + summary["state_republishes"], (key, summary)
        log = (tmp_path / key / "logs" / "bridge.log").read_text(encoding="utf-8")
        domains.add(log.split("ROS_DOMAIN_ID=", 1)[1].split()[0])
    assert len(domains) == 2
    assert results["a"].controller == "adbsmc" and results["b"].controller == "ctpd"


def level(v) -> int:
    """A DiagnosticStatus level as an int (rclpy gives the message's byte field and constants as bytes)."""
    return int.from_bytes(v, "little") if isinstance(v, (bytes, bytearray)) else int(v)


def levels():
    """(OK, WARN, ERROR) of diagnostic_msgs/DiagnosticStatus as ints."""
    from diagnostic_msgs.msg import DiagnosticStatus

    return level(DiagnosticStatus.OK), level(DiagnosticStatus.WARN), level(DiagnosticStatus.ERROR)


class Probe:
    """An in-process rclpy participant on the graph's domain: records every command (step tag, torques),
    every controller and bridge status (level, message, values), and publishes states and virtual
    disturbances. RELIABLE readers deep enough for every message of a test (DDS fills them from its own
    threads: a lagging spin loses nothing)."""

    def __init__(self, g, node, ex):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.g, self.node, self.ex = g, node, ex
        self.cmds: list[tuple[int, np.ndarray]] = []  # (step tag, torques) in arrival order
        self.ctrl: list[dict] = []    # controller statuses: {"level", "message", **values}
        self.bridge: list[dict] = []  # bridge statuses
        deep = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(Float64MultiArray, "/effort_controller/commands", self._on_cmd, deep)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, deep)
        # the controller's reference and internals, read and dropped: a controller with wait_for_subscribers
        # = 1 answers no state before they matched — and with them the command reader above, announced
        # earlier on the same reliable, ordered discovery stream: the probe gets the node's every command
        last = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        for topic in ("/adbsmc_controller/reference", "/adbsmc_controller/internals"):
            node.create_subscription(JointState, topic, lambda _m: None, last, raw=True)
        rel = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_state = node.create_publisher(JointState, "/joint_states", rel)
        self.pub_virtual = node.create_publisher(Float64MultiArray, "/adbsmc_controller/virtual_disturbance", rel)
        self._JointState, self._Float64MultiArray = JointState, Float64MultiArray

    def _on_cmd(self, m) -> None:
        self.cmds.append((int(m.layout.data_offset), np.array(m.data)))

    def _on_diag(self, m) -> None:
        for st in m.status:
            entry = {"level": level(st.level),
                     "message": st.message, **{kv.key: kv.value for kv in st.values}}
            if st.name == CONTROL_STATUS:
                self.ctrl.append(entry)
            elif st.name == BRIDGE_STATUS:
                self.bridge.append(entry)

    def until(self, cond, what: str, timeout: float = TIMEOUT) -> None:
        """Spin until ``cond()``; fail naming ``what`` after ``timeout`` (a bound, not a verdict)."""
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise AssertionError(f"waited {timeout:.0f} s for {what}; last controller statuses "
                                     f"{self.ctrl[-3:]}, last bridge status {self.bridge[-1:]}, "
                                     f"{len(self.cmds)} commands received")
            self.g.check()
            self.ex.spin_once(timeout_sec=0.01)

    def statuses(self, n: int, what: str) -> list[dict]:
        """The next ``n`` controller statuses (the node's own 10 Hz events, not a window of ours)."""
        n0 = len(self.ctrl)
        self.until(lambda: len(self.ctrl) >= n0 + n, f"{n} more controller statuses ({what})")
        return self.ctrl[n0:n0 + n]

    def send_state(self, k: int, q=None) -> None:
        msg = self._JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
        msg.name = list(PANDA)
        msg.position = array.array("d", HOME if q is None else q)
        msg.velocity = array.array("d", [0.0] * 7)
        msg.effort = array.array("d", [0.0] * 7)
        self.pub_state.publish(msg)

    def answer(self, k: int, q=None) -> np.ndarray:
        """Send state k until its answer (the command tagged k) is in; state k again every 0.1 s while
        discovery settles (a repeat is answered with the same command, the law not stepped twice)."""
        while True:
            self.send_state(k, q)
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                if self.cmds and self.cmds[-1][0] == k:
                    return self.cmds[-1][1]
                self.g.check()
                self.ex.spin_once(timeout_sec=0.005)
            assert time.monotonic() < self._answer_deadline, f"state {k} not answered within {TIMEOUT:.0f} s"

    def answer_all(self, ks, q=None) -> np.ndarray:
        """Answer the states ``ks`` one after the other (each waits for the answer to the previous)."""
        self._answer_deadline = time.monotonic() + TIMEOUT
        tau = None
        for k in ks:
            tau = self.answer(k, q)
        return tau

    def virtual(self, values) -> None:
        self.pub_virtual.publish(self._Float64MultiArray(data=array.array("d", values)))


@contextlib.contextmanager
def probe(g):
    with g.participant("fault_probe") as (node, ex):
        yield Probe(g, node, ex)


def _num(status: dict, key: str) -> float:
    return float(status[key])


RAMP_STEP = 900.0 * 0.001  # N·m per watchdog tick: the smooth start's default rate bound 900 N·m/s · 1 ms


def rate_bound_ramp(tau0: np.ndarray, step: float) -> list[np.ndarray]:
    """The ramp to 0 the rate bound prescribes from ``tau0``: every cycle each joint moves min(step, |τ|)
    towards 0 (so it reaches exactly 0 after ceil(|τ|/step) cycles); the first element is ``tau0``."""
    out = [np.array(tau0, dtype=float)]
    while np.any(out[-1]):
        t = out[-1]
        out.append(t - np.clip(t, -step, step))
    return out


def _quiet_at_zero(p: Probe, n: int) -> bool:
    """The last ``n`` controller statuses all say: states lost, the watchdog holds 0, nothing answered or
    published in between (the node's own counters), the last answered step is the newest tag received,
    and every command the node says it published has arrived."""
    last = p.ctrl[-n:]
    if len(last) < n or not p.cmds:
        return False
    keys = ("commands", "commands_published", "watchdog_cycles", "last_step")
    return (all(s["ramp"] == "at_zero" for s in last) and all(s[k] == last[0][k] for s in last for k in keys)
            and int(last[-1]["last_step"]) == max(tag for tag, _ in p.cmds)
            and int(last[-1]["commands_published"]) == len(p.cmds))


def test_bridge_killed_controller_ramps_to_zero_and_goes_quiet(tmp_path):
    """SIGKILL the bridge mid-run: the controller's wall-clock watchdog ramps its command to exactly 0
    at the rate bound (every cycle min(0.9 N·m, |τ|) per joint from the torque answering the last
    state), then publishes nothing more (a forward controller would hold a stale torque); its status
    says WARN with the ramp at_zero for as long as no state comes (it said OK once at 0)."""
    OK, WARN, _ = levels()
    with Graph(log_dir=str(tmp_path)) as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", expect_exit=False,
                     params={"timing": "lockstep", "command_reliability": "reliable"})
        # watchdog_timeout 0.5 s: a scheduler stall shorter than that cannot ramp before the kill, and a
        # longer one only ramps early — what follows is judged on the ramp after the last answered state
        # (its step tag), whatever happened before; command_depth: the probe gets every command sent
        g.start_node("controller", CONTROLLER, expect_exit=False,
                     params={"use_sim_time": True, "state_reliability": "reliable", "watchdog_timeout": 0.5,
                             "controller": "impedance", "command_depth": 100000, "wait_for_subscribers": 1})
        with probe(g) as p:
            # running normally: OK, with commands answered (the status computed after the first answer)
            p.until(lambda: any(s["level"] == OK and int(s["commands"]) > 0 for s in p.ctrl),
                    "an OK controller status with commands > 0")

            def loaded():
                # a 5 N·m virtual disturbance on joints 1-2 is added to the law's output: the impedance law
                # pushes back, the command swings up to ~4.5 N·m once it lands and by ~1-3 N·m for the next
                # second (sim time); above 2 N·m the ramp to check has at least 3 cycles of 0.9 N·m
                p.virtual([5.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0])
                return bool(p.cmds) and p.cmds[-1][0] >= 200 and np.abs(p.cmds[-1][1]).max() > 2.0
            p.until(loaded, "a command above 2 N·m (the virtual disturbance applied) from step 200 on")
            g.signal("bridge", signal.SIGKILL)
            g.forget_failure("bridge")
            p.until(lambda: _quiet_at_zero(p, 4),
                    "4 controller statuses in a row with ramp at_zero and unchanged counters, every command in")
            quiet = p.ctrl[-4:]
            # nothing more: the next statuses (the node's own events) count no further command
            more = p.statuses(3, "after the ramp")
            assert g.nodes["controller"].running()
        cmds = list(p.cmds)
        ctrl = list(p.ctrl)

    for s in quiet + more:
        assert s["level"] == WARN and s["ramp"] == "at_zero", s
        assert s["tau_held_norm"] == "0.000" and _num(s, "state_age_s") >= 0.5, s
        for k in ("commands", "commands_published", "watchdog_cycles", "last_step"):
            assert s[k] == quiet[0][k], (k, s, quiet[0])
    assert len(cmds) == int(quiet[0]["commands_published"]), "a command beyond those the controller counts"
    assert [_num(s, "state_age_s") for s in more] == sorted(_num(s, "state_age_s") for s in more)
    # the ramp: the commands tagged with the last answered step K, in order — the law's answer to state K,
    # then the watchdog's cycles (they keep K's tag); byte-identical repeats are answers to the bridge
    # republishing state K before it died
    K = int(quiet[0]["last_step"])
    seq = [tau for tag, tau in cmds if tag == K]
    ramp = [seq[0]] + [b for a, b in zip(seq, seq[1:]) if not np.array_equal(a, b)]
    expected = rate_bound_ramp(seq[0], RAMP_STEP)
    # (the kill lands some steps after the > 2 N·m the probe saw: the answer to K is whatever the law
    # sent then; the multi-cycle ramp is checked cycle by cycle in test_states_stop_… as well)
    assert len(expected) > 1, f"a torque to ramp from: the answer to state {K} is {seq[0]}"
    assert len(ramp) == len(expected), (len(ramp), len(expected), ramp[-3:])
    for got, want in zip(ramp, expected):
        np.testing.assert_array_equal(got, want)  # same float operations: exact
    assert np.all(ramp[-1] == 0.0)
    assert len(ramp) - 1 <= int(quiet[0]["watchdog_cycles"])
    # statuses while the ramp ran (the ramp lasts ~|τ|/0.9 ms, less than a status period: seen or not)
    # say so and hold a torque between the answer's and 0
    for s in ctrl:
        if s["ramp"] == "ramping":
            assert s["level"] == WARN and 0.0 <= _num(s, "tau_held_norm"), s


def test_injector_killed_has_no_effect_on_safety(tmp_path):
    """Kill the injector mid-run (lockstep, waiting for its disturbance): the bridge runs on, stops
    waiting for the disturbance publisher that is gone, with no FCI error, finite state and the arm
    still on the reference. The bridge runs until stopped: the kill is mid-run by construction."""
    _, _, ERROR = levels()
    with Graph(log_dir=str(tmp_path)) as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", expect_exit=False, params={
            "timing": "lockstep", "command_reliability": "reliable", "command_timeout": 0.5,
            "lockstep_wait_disturbance": True, "summary_path": str(tmp_path / "bridge.json")})
        g.start_node("injector", "adbsmc_ros.nodes.injector_node", expect_exit=False,
                     params={"scenario": "random", "use_sim_time": True})
        g.start_node("controller", CONTROLLER, expect_exit=False,
                     params={"use_sim_time": True, "state_reliability": "reliable"})
        with probe(g) as p:
            # the injector gates the steps: the bridge waited for its disturbances
            p.until(lambda: p.bridge and int(p.bridge[-1]["disturbances_waited"]) > 0,
                    "a bridge status with disturbances_waited > 0")
            waited_at_kill = int(p.bridge[-1]["disturbances_waited"])
            g.signal("injector", signal.SIGKILL)
            g.forget_failure("injector")
            n_kill = len(p.bridge)

            def runs_without_it():
                # 1000 steps with neither a disturbance waited for nor a wait timed out: the bridge saw
                # the publisher go and stopped waiting (statuses are in order: the counters only rise)
                if len(p.bridge) <= n_kill:
                    return False
                last = p.bridge[-1]
                same = [s for s in p.bridge[n_kill:] if s["disturbances_waited"] == last["disturbances_waited"]
                        and s["disturbance_timeouts"] == last["disturbance_timeouts"]]
                return int(last["step"]) - int(same[0]["step"]) >= 1000
            p.until(runs_without_it, "1000 bridge steps after the kill without waiting for a disturbance")
            statuses = list(p.bridge)
        assert g.stop("bridge") == 0
    s = json.load(open(tmp_path / "bridge.json", encoding="utf-8"))
    assert all(st["level"] != ERROR and st["current_errors"] == "" for st in statuses)
    assert s["current_errors"] == [] or s["current_errors"] == "", s["current_errors"]
    assert s["all_finite"] and not s["diverged"]
    assert s["misses_timeout"] == 0  # the controller answered every step
    # killed mid-run: it had gated steps, and many steps ran after it was gone
    assert 0 < waited_at_kill <= s["disturbances_waited"] < s["steps"] - 1000, (waited_at_kill, s["disturbances_waited"])
    from adbsmc_ros.core.config import load_panda_setup

    q_d = load_panda_setup(None).reference(s["steps"] * 0.001).q_d
    # tracking after the run without the injector (its last disturbance held by the bridge): well inside
    # 0.05 rad (errors are ~1e-3 rad in every run)
    assert np.abs(np.array(s["final"]["q"]) - q_d).max() < 0.05


@pytest.mark.parametrize("watchdog", ["on", "off"])
def test_states_stop_status_warns_with_the_ramp_until_states_come_back(tmp_path, watchdog):
    """A real controller answering states this test sends (paced by the answers): the states stop, and the
    status says WARN — with the watchdog, `ramping` (the held torque falling), then `at_zero` (0 held),
    for as long as no state comes (it said OK again once at 0); without it (sim time), `off` with the
    last torque still held. States again: OK. Judged on the node's own statuses and counters only."""
    OK, WARN, _ = levels()
    # the watchdog ramps at 25 N·m/s (0.025 N·m per 1 ms tick): ~5 N·m take ≥ 200 ticks, i.e. ≥ 4 status
    # periods of 0.05 s of the same executor — a status during the ramp is certain, whatever the load
    params = {"max_state_age": 0.0, "warn_period": 0.0, "diagnostics_period": 0.05, "smooth_start_rate": 25.0,
              "command_depth": 100000, "wait_for_subscribers": 1}
    params.update({"watchdog_timeout": 0.5} if watchdog == "on" else {"use_sim_time": True})
    off = list(HOME)
    off[0] += 0.3  # 0.3 rad off the reference on joint 1: the law asks for a large torque
    with Graph(log_dir=str(tmp_path)) as g:
        g.start_node("controller", CONTROLLER, expect_exit=False, params=params)
        g.wait_for_output("controller", "ready", timeout=TIMEOUT)
        with probe(g) as p:
            n = 200
            tau = p.answer_all(range(n), q=off)  # the output climbs at 0.025 N·m per state
            held = float(np.linalg.norm(tau))
            assert held > 1.0, f"a torque to ramp down from (|τ| = {held:.3f} N·m after {n} states)"
            lost = "off" if watchdog == "off" else "at_zero"
            p.until(lambda: p.ctrl and p.ctrl[-1]["ramp"] == lost and int(p.ctrl[-1]["commands"]) == n,
                    f"a controller status with ramp {lost} after the last of {n} answered states")
            during = [s for s in p.ctrl if int(s["commands"]) == n]
            published = int(p.ctrl[-1]["commands_published"])
            p.until(lambda: len(p.cmds) >= published, f"the {published} commands the controller counts")
            # the commands after the answer to state n - 1 keep its tag: the watchdog's ramp
            ramp = [c for tag, c in p.cmds if tag == n - 1]
            after = p.statuses(3, "no state")
            assert g.nodes["controller"].running()
            # states again (continuing the stamps): OK once one was answered within the timeout
            k = n

            def resumed():
                nonlocal k
                p.answer_all([k], q=off)
                k += 1
                s = p.ctrl[-1]
                return int(s["commands"]) > n and s["level"] == OK and s["ramp"] == "none"
            p.until(resumed, "an OK controller status after states resumed")
            back = p.ctrl[-1]

    for s in after:  # for as long as no state comes: WARN, nothing answered
        assert s["level"] == WARN and s["ramp"] == lost and int(s["commands"]) == n, s
        assert _num(s, "state_age_s") >= (0.5 if watchdog == "on" else 0.05), s
    ages = [_num(s, "state_age_s") for s in after]
    assert ages == sorted(ages) and int(after[-1]["last_step"]) == n - 1, after
    if watchdog == "on":
        ramping = [s for s in during if s["ramp"] == "ramping"]
        assert ramping, [(s["ramp"], s["tau_held_norm"]) for s in during]
        for s in ramping:
            assert s["level"] == WARN and 0.0 < _num(s, "tau_held_norm") <= held + 5e-4, s
        norms = [_num(s, "tau_held_norm") for s in ramping]
        assert norms == sorted(norms, reverse=True), norms  # the held torque falls
        # cycle by cycle the rate bound's ramp from the answer to the last state (same float operations:
        # exact), ending at exactly 0; byte-identical repeats would be answers to a state sent twice
        ramp = [ramp[0]] + [b for a, b in zip(ramp, ramp[1:]) if not np.array_equal(a, b)]
        expected = rate_bound_ramp(tau, 25.0 * 0.001)
        assert len(ramp) == len(expected) > 40, (len(ramp), len(expected))
        for got, want in zip(ramp, expected):
            np.testing.assert_array_equal(got, want)
        for s in after:
            assert s["tau_held_norm"] == "0.000" and int(s["watchdog_cycles"]) > 0, s
    else:
        for s in after:  # no watchdog: the last torque stays, and the status says so
            assert s["tau_held_norm"] == f"{held:.3f}" and int(s["watchdog_cycles"]) == 0, s
    assert int(back["commands"]) > n and back["message"] == "running", back
