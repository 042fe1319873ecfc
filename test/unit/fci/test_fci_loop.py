"""The bridge's FCI loop on a fake clock: every timing rule deterministic, whatever the machine's load.

No rclpy, no MuJoCo, no wall time: :class:`FakeClock` is an event queue in integer nanoseconds (its
``wait`` runs the next due callback, as ``spin_once`` does, or advances to the timeout), the backend
is FCI's real torque rules (:class:`adbsmc_ros.fci.rules.FciRules`) over a frozen arm, or (robot-paced, as
fci_bridge runs) a fake libfranka-like robot with the real command guard as the loop's write filter, and
the controller is a script that answers state k after a chosen latency (or not at all). Expected values
follow from the rules and the script (cycle arithmetic), not from running the code.
"""
from __future__ import annotations

import heapq


import numpy as np
import pytest

from adbsmc_ros.fci.backend import RobotBackend, RobotState
from adbsmc_ros.fci.rules import COMMUNICATION_CONSTRAINTS_VIOLATION, FciRules
from adbsmc_ros.fci.bridge_loop import BridgeLoop, LoopConfig, LoopStop, NoHooks, PacketRules
from adbsmc_ros.fci.step_tag import step_of_stamp

DT = 1_000_000  # 1 ms in ns
US = 1_000
MS = 1_000_000
Q_HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
FCI_MAX_MISSES = 20  # libfranka: 20 lost packets in a row abort the motion


class FakeClock:
    """Integer-ns time; ``wait`` runs the next callback due before the timeout (then returns, like
    ``spin_once``) or advances to the timeout. :meth:`oversleep` makes one wait return late (the bridge's
    process did not run)."""

    def __init__(self):
        self.t = 0
        self._q = []
        self._seq = 0
        self.waits = 0
        self._stall = None

    def oversleep(self, from_t: int, extra: int) -> None:
        """The first wait that starts at or after ``from_t`` returns ``extra`` ns late."""
        self._stall = (from_t, extra)

    def now_ns(self) -> int:
        return self.t

    def at(self, t: int, fn) -> None:
        heapq.heappush(self._q, (t, self._seq, fn))
        self._seq += 1

    def sleep_until(self, t_ns: int) -> None:
        self.t = max(self.t, t_ns)

    def wait(self, timeout_ns: int) -> None:
        assert timeout_ns >= 0, "negative wait"
        self.waits += 1
        if self.waits > 10_000_000:
            raise LoopStop  # a loop that never ends fails the test instead of hanging it
        end = self.t + timeout_ns
        extra = 0
        if self._stall is not None and self.t >= self._stall[0]:
            extra, self._stall = self._stall[1], None
        if self._q and self._q[0][0] <= end:
            t, _, fn = heapq.heappop(self._q)
            self.t = max(self.t, t) + extra
            fn()
            return
        self.t = end + extra


class FrozenArm:
    """A :class:`RobotBackend` with FCI's real torque rules over an arm that never moves (loop-paced).

    ``stall[k]`` ns are spent inside write of cycle k (a slow plant step). ``written[k]`` is what cycle k
    got (None, or a copy of the torque); ``stopped[k]`` whether the brakes held in cycle k."""

    paced = False
    hardware_id = "frozen"

    def __init__(self, clock: FakeClock, stall: dict[int, int] | None = None):
        self.n, self.control_dt = 7, DT * 1e-9
        self.fci = FciRules()
        self.clock = clock
        self.stall = stall or {}
        self.k = 0
        self.state = RobotState(Q_HOME.copy(), np.zeros(7), np.zeros(7), 0)
        self.written: list = []
        self.stopped: list[bool] = []

    def read(self):
        self.state.time_ns = self.k * DT
        return self.state

    def write(self, tau):
        self.written.append(None if tau is None else np.array(tau, dtype=float))
        out = self.fci.cycle(tau, self.state.q, self.state.dq)
        self.stopped.append(out.stopped)
        self.clock.t += self.stall.get(self.k, 0)
        self.k += 1
        return out.new_errors

    @property
    def running(self):
        return self.fci.running

    def mode(self):
        return self.fci.state.mode.name

    def errors(self):
        return tuple(self.fci.state.errors)

    def abort(self, error):
        self.fci.abort(error)

    def recover(self):
        self.fci.recover()

    def counters(self):
        st = self.fci.state
        return {"cycles": st.cycles, "commands_received": st.commands_received, "rejected": st.rejected}


class ScriptedController(NoHooks):
    """Hooks of the loop: records publications; answers state k with zeros tagged as the controller node
    tags (``step_of_stamp`` of the state's time: k for a simulator, whose time is k·dt) after ``latency(k)``
    ns (None: no answer), and optionally a second, duplicate answer ``echo`` ns later."""

    def __init__(self, clock: FakeClock, latency=lambda k: 100 * US, echo: int | None = None):
        self.clock = clock
        self.latency = latency
        self.echo = echo
        self.loop: BridgeLoop | None = None
        self.pub_t: dict[int, int] = {}
        self.republished = 0

    def publish(self, k, state, republish):
        if republish:
            self.republished += 1
        else:
            assert k not in self.pub_t, f"state {k} published twice"
            self.pub_t[k] = self.clock.t
        lat = self.latency(k)
        if lat is None:
            return
        cmd = np.zeros(7)
        tag = step_of_stamp(state.time_ns, DT)
        self.clock.at(self.clock.t + lat, lambda: self.loop.offer_command(cmd, tag))
        if self.echo is not None:
            self.clock.at(self.clock.t + lat + self.echo, lambda: self.loop.offer_command(cmd, tag))


def make(timing="realtime", n_steps=300, latency=lambda k: 100 * US, stall=None, echo=None, **cfg):
    clock = FakeClock()
    arm = FrozenArm(clock, stall)
    ctrl = ScriptedController(clock, latency, echo)
    loop = BridgeLoop(arm, clock, LoopConfig(timing=timing, control_dt_ns=DT, n_steps=n_steps, **cfg), ctrl)
    ctrl.loop = loop
    return loop, arm, ctrl, clock


def test_the_frozen_arm_is_a_robot_backend():
    clock = FakeClock()
    assert isinstance(FrozenArm(clock), RobotBackend)


# -- lost packets ---------------------------------------------------------------------------------

def test_success_rate_over_the_last_100_cycles():
    p = PacketRules(20, 100)
    p.start()
    p.ok()  # cycle 1: ok
    for k in range(2, 201):  # cycles 2..200; the last 100 hold 10 misses (every 10th)
        if k > 100 and k % 10 == 0:
            p.miss()
        else:
            p.ok()
    assert p.success_rate(running=True) == pytest.approx(0.90)
    assert p.success_rate(running=False) == 0.0  # no loop runs: 0
    fresh = PacketRules(20, 100)
    fresh.ok()
    fresh.miss()
    assert fresh.success_rate(True) == pytest.approx(0.5)  # before 100 cycles: over the cycles so far


def test_idle_before_the_first_command_counts_no_misses():
    first = 50  # the controller answers nothing before state 50
    loop, arm, ctrl, clock = make(n_steps=100, latency=lambda k: None if k < first else 100 * US)
    loop.run()
    assert loop.packets.lost == 0 and loop.error_events == []
    assert all(arm.stopped[:first]) and not any(arm.stopped[first:])  # Idle (braked) until the first command
    assert loop.first_command_step == first and loop.success_rate() == 1.0


# -- realtime: the schedule -----------------------------------------------------------------------

def test_states_are_published_on_schedule_never_early_even_with_callbacks_in_the_gap():
    """A controller answering twice per state (the second answer lands in the gap between the step of k
    and T_{k+1}, where the old wait loop published at once): every state still goes out at T_k exactly."""
    n = 300
    loop, arm, ctrl, clock = make(n_steps=n, latency=lambda k: 100 * US, echo=50 * US)
    loop.run()
    t0 = ctrl.pub_t[0]
    expected = {k: t0 + k * DT for k in range(n)}
    assert ctrl.pub_t == expected
    assert loop.counters.jitter_early == 0 and loop.counters.jitter_min_ns == 0 and loop.counters.jitter_max_ns == 0
    assert loop.packets.lost == 0 and loop.counters.late_commands == 0 and loop.counters.bridge_overruns == 0
    # each echo is a duplicate, never used for k+1 (the last one comes after the run)
    assert loop.counters.commands_used == n and loop.counters.commands_stale == n - 1


def test_early_wakeups_are_not_published_early_with_busy_wait():
    loop, arm, ctrl, clock = make(n_steps=100, latency=lambda k: 100 * US, echo=50 * US, busy_wait_ns=200 * US)
    loop.run()
    t0 = ctrl.pub_t[0]
    assert ctrl.pub_t == {k: t0 + k * DT for k in range(100)}
    assert loop.counters.jitter_early == 0


T0 = 2 * DT  # the realtime loop schedules state 0 two periods after its start (fake time 0)


def test_positive_jitter_is_recorded_with_its_size():
    """The wait towards T_5 overshoots by 300 µs (under the 500 µs overrun margin): jitter, schedule kept."""
    loop, arm, ctrl, clock = make(n_steps=20, latency=lambda k: 100 * US)
    clock.oversleep(T0 + 4 * DT + 100 * US, 300 * US)  # starts after the step of 4 (its command at T_4 + 100 µs)
    loop.run()
    assert ctrl.pub_t[4] == T0 + 4 * DT
    assert ctrl.pub_t[5] == T0 + 5 * DT + 300 * US
    assert ctrl.pub_t[6] == T0 + 6 * DT  # schedule kept
    assert loop.counters.jitter_max_ns == 300 * US and loop.counters.jitter_over_100us == 1 and loop.counters.jitter_over_500us == 0
    assert loop.counters.bridge_overruns == 0 and loop.packets.lost == 0


# -- realtime: the bridge's own stalls are not the controller's -------------------------------------

def test_bridge_stall_in_the_plant_step_is_an_overrun_not_a_controller_miss():
    """A 10 ms stall inside the step of cycle 100: state 101 goes out 9+ ms late. The schedule restarts
    there, the controller keeps a full period: no lost packet, no late command, no error."""
    n = 300
    loop, arm, ctrl, clock = make(n_steps=n, latency=lambda k: 100 * US, stall={100: 10 * MS})
    loop.run()
    assert loop.packets.lost == 0 and loop.counters.late_commands == 0 and loop.error_events == []
    assert loop.counters.commands_used == n
    assert loop.counters.bridge_overruns == 1 and loop.counters.resyncs == 1
    # state 101 due at T_101 = pub(100) + 1 ms; it went out after the 10 ms step: 100 µs + 10 ms after pub(100)
    late = ctrl.pub_t[101] - (ctrl.pub_t[100] + DT)
    assert late == 100 * US + 10 * MS - DT
    assert loop.counters.slipped_cycles == late // DT == 9
    assert all(ctrl.pub_t[k + 1] - ctrl.pub_t[k] == DT for k in range(101, n - 1))  # back on a 1 ms grid


def test_bridge_oversleeping_its_deadline_is_an_overrun_not_a_controller_miss():
    """The bridge's wait for the command of state 50 returns 10 ms late (its process did not run): the
    command that came meanwhile is used, nothing counts against the controller."""
    loop, arm, ctrl, clock = make(n_steps=200, latency=lambda k: 700 * US)
    clock.oversleep(T0 + 50 * DT, 10 * MS)  # the wait for the command of state 50 (starts at T_50)
    loop.run()
    assert ctrl.pub_t[50] == T0 + 50 * DT
    assert loop.packets.lost == 0 and loop.counters.late_commands == 0 and loop.error_events == []
    assert loop.counters.commands_used == 200 and arm.written[50] is not None
    # two overruns from the one stall: waking 9.7 ms after the deadline of 50, then publishing 51 that late
    assert loop.counters.bridge_overruns == 2 and loop.counters.resyncs == 1


def test_a_long_bridge_stall_never_raises_communication_constraints_violation():
    loop, arm, ctrl, clock = make(n_steps=200, latency=lambda k: 100 * US, stall={50: 50 * MS, 120: 30 * MS})
    loop.run()
    assert loop.error_events == [] and arm.errors() == () and loop.packets.lost == 0
    assert loop.counters.slipped_cycles == (50 * MS + 100 * US - DT) // DT + (30 * MS + 100 * US - DT) // DT


# -- realtime: the controller's misses ------------------------------------------------------------

def _silent(first: int, count: int):
    return lambda k: None if first <= k < first + count else 100 * US


def test_controller_stall_of_19_cycles_is_survived():
    loop, arm, ctrl, clock = make(n_steps=300, latency=_silent(100, FCI_MAX_MISSES - 1))
    loop.run()
    assert loop.error_events == [] and arm.errors() == ()
    assert loop.packets.lost == FCI_MAX_MISSES - 1 and loop.packets.max_consecutive == FCI_MAX_MISSES - 1
    assert all(arm.written[k] is None for k in range(100, 119)) and not any(arm.stopped[1:])
    assert loop.counters.bridge_overruns == 0


def test_controller_stall_of_20_cycles_aborts_on_the_20th():
    loop, arm, ctrl, clock = make(n_steps=300, latency=_silent(100, FCI_MAX_MISSES))
    loop.run()
    assert [e["error"] for e in loop.error_events] == [COMMUNICATION_CONSTRAINTS_VIOLATION]
    ev = loop.error_events[0]
    assert ev["step"] == 100 + FCI_MAX_MISSES - 1 and ev["last_command_step"] == 99
    assert not arm.stopped[118] and arm.stopped[119]  # the 20th lost cycle is already braked
    assert all(arm.stopped[119:])  # and the robot stays stopped although commands come again
    assert arm.errors() == (COMMUNICATION_CONSTRAINTS_VIOLATION,) and loop.success_rate() == 0.0


def test_a_late_command_is_lost_and_never_used_for_the_next_state():
    """State 50 is answered 1.2 ms after its publication: after its deadline (1 ms)."""
    loop, arm, ctrl, clock = make(n_steps=100, latency=lambda k: 1200 * US if k == 50 else 100 * US)
    loop.run()
    assert loop.counters.late_commands == 1 and loop.packets.lost == 1 and loop.error_events == []
    assert arm.written[50] is None and arm.written[51] is not None
    assert loop.counters.commands_used == 99 and loop.counters.bridge_overruns == 0


def test_answer_at_the_deadline_is_in_time():
    loop, arm, ctrl, clock = make(n_steps=50, latency=lambda k: DT)  # exactly T_{k+1}
    loop.run()
    assert loop.packets.lost == 0 and loop.counters.late_commands == 0 and loop.counters.commands_used == 50


def test_hold_last_command_counts_no_miss():
    loop, arm, ctrl, clock = make(n_steps=200, latency=_silent(100, 50), hold_last_command=True)
    loop.run()
    assert loop.packets.lost == 0 and loop.error_events == [] and loop.counters.commands_held == 50


# -- lockstep -------------------------------------------------------------------------------------

def test_lockstep_waits_for_every_command_and_counts_exactly():
    n = 500
    loop, arm, ctrl, clock = make("lockstep", n_steps=n, latency=lambda k: 37 * MS if k % 100 == 0 else 300 * US)
    loop.run()
    assert loop.counters.commands_used == n and loop.counters.misses_timeout == 0 and loop.packets.lost == 0
    assert sorted(ctrl.pub_t) == list(range(n)) and all(w is not None for w in arm.written)


def test_lockstep_first_state_republished_until_answered():
    loop, arm, ctrl, clock = make("lockstep", n_steps=10, latency=lambda k: 120 * MS if k == 0 else 100 * US,
                                  republish_ns=50 * MS)
    loop.run()
    assert ctrl.republished == 2  # at 50 and 100 ms; the answer comes at 120 ms
    assert loop.counters.commands_used == 10


class LossyController(ScriptedController):
    """The answers to the first publication of the ``lost`` steps never arrive (a best-effort link lost the
    state or the command); a republished state is answered."""

    def __init__(self, clock, lost):
        super().__init__(clock)
        self.lost = set(lost)

    def publish(self, k, state, republish):
        if k in self.lost and not republish:
            self.pub_t[k] = self.clock.t
            return
        super().publish(k, state, republish)


@pytest.mark.parametrize("republish_ms", [50, 1000])
def test_lockstep_republishes_a_state_whose_answer_was_lost(republish_ms):
    """Lockstep over best-effort links: a state whose answer is lost goes out again every republish period
    until answered, so the step is not missed; with a period longer than the command timeout (500 ms) it
    times out first (a miss)."""
    clock = FakeClock()
    ctrl = LossyController(clock, lost=(5, 7))
    loop = BridgeLoop(FrozenArm(clock), clock, LoopConfig(timing="lockstep", control_dt_ns=DT, n_steps=20,
                                                          command_timeout_ns=500 * MS, republish_ns=republish_ms * MS),
                      ctrl)
    ctrl.loop = loop
    loop.run()
    if republish_ms < 500:
        assert loop.counters.state_republishes == 2 and ctrl.republished == 2
        assert loop.counters.commands_used == 20 and loop.counters.misses_timeout == 0
        assert clock.t >= 2 * republish_ms * MS  # each lost step waited one period
        assert loop.latency_stats()["max_us"] >= republish_ms * 1000  # the round trip counts from the first
    else:
        assert loop.counters.state_republishes == 0 and loop.counters.misses_timeout == 2 and loop.counters.commands_used == 18


def test_lockstep_dead_controller_aborts_on_the_20th_step_then_stops_waiting():
    timeout = 50 * MS
    loop, arm, ctrl, clock = make("lockstep", n_steps=1000, latency=lambda k: None if k >= 200 else 100 * US,
                                  command_timeout_ns=timeout)
    loop.run()
    ev = loop.error_events[0]
    assert ev["step"] - ev["last_command_step"] == FCI_MAX_MISSES
    assert loop.counters.misses_timeout == 800 and loop.counters.misses_without_wait == 800 - FCI_MAX_MISSES
    # only the first 20 steps after the kill waited (command_timeout each); fake time, exact
    t_last = ctrl.pub_t[999]
    assert t_last - ctrl.pub_t[200] == FCI_MAX_MISSES * timeout


class RevivingController(ScriptedController):
    """Answers the states before ``silent_from``, none from there to ``back_at``; at state ``back_at`` it comes
    back: first (at once) a stale answer tagged for the state before, then every state from ``back_at`` on."""

    def __init__(self, clock, silent_from: int, back_at: int):
        super().__init__(clock, latency=lambda k: 100 * US if k < silent_from or k >= back_at else None)
        self.back_at = back_at

    def publish(self, k, state, republish):
        if k == self.back_at and not republish:
            tag = step_of_stamp(state.time_ns, DT) - 1
            self.clock.at(self.clock.t, lambda: self.loop.offer_command(np.zeros(7), tag))
        super().publish(k, state, republish)


def test_lockstep_with_one_allowed_miss_waits_again_after_a_stale_answer():
    """max_consecutive_misses = 1: one timeout and the controller is presumed gone (steps run without waiting;
    on the fake clock no time passes then, so its scheduled answers never come); the stale answer it sends on
    coming back proves it alive, so the next step waits again and gets its answer — from state back_at + 1 on
    every step is answered. (Before the fix the stale answer's reset was undone in the same iteration: no step
    ever waited again and not one command more was used.)"""
    n, silent_from, back_at = 300, 100, 150
    clock = FakeClock()
    ctrl = RevivingController(clock, silent_from, back_at)
    loop = BridgeLoop(FrozenArm(clock), clock, LoopConfig(timing="lockstep", control_dt_ns=DT, n_steps=n,
                                                          command_timeout_ns=50 * MS, max_consecutive_misses=1), ctrl)
    ctrl.loop = loop
    loop.run()
    c = loop.counters
    # state silent_from waited its timeout; silent_from+1 .. back_at ran without waiting (the stale answer to
    # back_at - 1 came in the wait(0) of step back_at, too late for it)
    assert c.misses_timeout == back_at - silent_from + 1
    assert c.misses_without_wait == back_at - silent_from
    # the answer to state back_at came after its step (stale); every later state was waited for and answered
    assert c.commands_used == silent_from + (n - back_at - 1), c.step()
    assert loop.last_command_step == n - 1 and c.commands_stale == 2


def test_lockstep_refuses_a_robot_paced_backend():
    clock = FakeClock()
    arm = FrozenArm(clock)
    arm.paced = True
    with pytest.raises(ValueError, match="lockstep"):
        BridgeLoop(arm, clock, LoopConfig(timing="lockstep"))


# -- robot-paced (hardware-like) ------------------------------------------------------------------

class PacedArm(FrozenArm):
    """read() blocks until the robot's next 1 ms cycle (the robot is the clock), ``skip[k]`` extra
    cycles pass unseen before read k returns (the bridge was late: the robot ran without it)."""

    paced = True

    def __init__(self, clock, skip=None, early=None):
        super().__init__(clock)
        self.skip = skip or {}
        self.early = early or {}
        self.robot_k = -1
        self.t0 = 5 * MS

    def read(self):
        self.robot_k += 1 + self.skip.get(self.k, 0)
        due = self.t0 + self.robot_k * DT - self.early.get(self.k, 0)
        self.clock.t = max(self.clock.t, due)
        self.state.time_ns = self.robot_k * DT
        return self.state


def test_robot_paced_loop_counts_skipped_robot_cycles_as_bridge_overruns():
    clock = FakeClock()
    arm = PacedArm(clock, skip={40: 3})
    ctrl = ScriptedController(clock, lambda k: 100 * US)
    loop = BridgeLoop(arm, clock, LoopConfig(timing="realtime", n_steps=100), ctrl)
    ctrl.loop = loop
    loop.run()
    assert loop.counters.bridge_overruns == 3 and loop.packets.lost == 0 and loop.counters.commands_used == 100


def test_robot_paced_negative_jitter_is_recorded():
    clock = FakeClock()
    arm = PacedArm(clock, early={30: 40 * US})
    ctrl = ScriptedController(clock, lambda k: 100 * US)
    loop = BridgeLoop(arm, clock, LoopConfig(timing="realtime", n_steps=60), ctrl)
    ctrl.loop = loop
    loop.run()
    assert loop.counters.jitter_min_ns == -40 * US and loop.counters.jitter_early == 1
    assert loop.counters.jitter_max_ns == 40 * US  # the next cycle comes a full period after the nominal one


def test_robot_paced_deadline_leaves_the_write_margin():
    clock = FakeClock()
    arm = PacedArm(clock)
    ctrl = ScriptedController(clock, lambda k: 900 * US if k == 10 else 100 * US)
    loop = BridgeLoop(arm, clock, LoopConfig(timing="realtime", n_steps=30, write_margin_ns=200 * US), ctrl)
    ctrl.loop = loop
    loop.run()
    assert loop.counters.late_commands == 1 and arm.written[10] is None  # 900 µs > 1 ms − 200 µs


def test_a_non_finite_command_stops_at_once_and_is_not_a_lost_packet():
    """libfranka refuses a NaN command immediately (checkFinite): the error names it at the step it came,
    and the packet rules do not count it as lost (no 20-miss grace, no communication error)."""
    from adbsmc_ros.fci.rules import COMMAND_NOT_FINITE

    loop, arm, ctrl, clock = make(n_steps=200)
    nan_at = 50

    def publish(k, state, republish, orig=ctrl.publish):
        if k == nan_at and not republish:
            ctrl.pub_t[k] = clock.t
            cmd = np.zeros(7)
            cmd[3] = np.nan
            clock.at(clock.t + 100 * US, lambda: loop.offer_command(cmd, k))
            return
        orig(k, state, republish)

    ctrl.publish = publish
    loop.run()
    assert [(e["error"], e["step"]) for e in loop.error_events] == [(COMMAND_NOT_FINITE, nan_at)]
    assert loop.packets.lost == 0 and arm.errors() == (COMMAND_NOT_FINITE,)
    assert arm.stopped[nan_at] and all(arm.stopped[nan_at:]) and not any(arm.stopped[1:nan_at])


# -- robot-paced with the command guard as the write filter (fci_bridge's loop) ---------------------

GUARD_RATE = 950.0  # N·m/s: fci_bridge's default tau_rate_max → 0.95 N·m per 1 ms cycle
GUARD_STEP = GUARD_RATE * DT * 1e-9
#: s of robot time: 50.5 ms, so that "more than the timeout since the last command" falls half a cycle
#: away from any cycle (no float tie at exactly 50 cycles)
GUARD_TIMEOUT = 0.0505
TAU_MAX = np.array([87.0] * 4 + [12.0] * 3)
T_ROBOT0 = 7_123 * MS  # the robot's clock at the first state: not 0 (libfranka's time runs since its start)


class PacedRobot:
    """A robot-paced backend as libfranka's torque control behaves (a fake: no robot here; franka-sim runs
    the real protocol in test_fci_bridge_*): ``read()`` blocks until the robot's next 1 ms cycle (robot
    time ``T_ROBOT0 + i·dt``; ``skip[k]`` robot cycles pass unseen before read k — the bridge was late),
    torque control runs from the start (until :meth:`abort`), ``tau_J_d`` is the last torque it received;
    ``written[k]`` is what cycle k got."""

    paced = True
    hardware_id = "paced"

    def __init__(self, clock: FakeClock, skip: dict[int, int] | None = None):
        self.n, self.control_dt = 7, DT * 1e-9
        self.clock = clock
        self.skip = skip or {}
        self.k = 0
        self.robot_i = -1
        self.state = RobotState(Q_HOME.copy(), np.zeros(7), np.zeros(7), 0)
        self.written: list = []
        self.err: tuple[str, ...] = ()

    def read(self):
        self.robot_i += 1 + self.skip.get(self.k, 0)
        self.clock.t = max(self.clock.t, 5 * MS + self.robot_i * DT)
        self.state.time_ns = T_ROBOT0 + self.robot_i * DT
        return self.state

    def write(self, tau):
        self.written.append(None if tau is None else np.array(tau, dtype=float))
        if tau is not None and not self.err:
            self.state.tau_J_d[:] = tau
        self.k += 1
        return ()

    @property
    def running(self):
        return not self.err

    def mode(self):
        return "Reflex" if self.err else "Move"

    def errors(self):
        return self.err

    def abort(self, error):
        self.err = (error,)

    def recover(self):
        self.err = ()
        return True, "recovered"

    def counters(self):
        return {}


class TorqueController(ScriptedController):
    """Answers state k with ``tau`` (tagged from the state's time) for k < ``until``, then nothing; records
    what the loop reports as written (``on_written``)."""

    def __init__(self, clock, tau, until=None, stop_at=None):
        super().__init__(clock, lambda k: None if until is not None and k >= until else 100 * US)
        self.tau = np.asarray(tau, dtype=float)
        self.stop_at = stop_at
        self.on_written_log: list = []

    def publish(self, k, state, republish):
        self.pub_t[k] = self.clock.t
        if self.stop_at is not None and k == self.stop_at:
            self.loop.request_stop()
        if self.latency(k) is None:
            return
        tag = step_of_stamp(state.time_ns, DT)
        self.clock.at(self.clock.t + self.latency(k), lambda: self.loop.offer_command(self.tau.copy(), tag))

    def on_written(self, k, state, tau):
        self.on_written_log.append((k, np.array(tau)))


def guarded(n_steps=400, tau=(3.0, 0, 0, 0, -2.0, 0, 0), until=None, skip=None, stop_at=None, **cfg):
    from adbsmc_ros.hardware.command_guard import CommandGuard

    clock = FakeClock()
    robot = PacedRobot(clock, skip)
    guard = CommandGuard(7, DT * 1e-9, GUARD_RATE, TAU_MAX, GUARD_TIMEOUT)
    ctrl = TorqueController(clock, tau, until, stop_at)
    loop = BridgeLoop(robot, clock, LoopConfig(timing="realtime", n_steps=n_steps, lost_packet_abort=False, **cfg),
                      ctrl, write_filter=guard)
    ctrl.loop = loop
    return loop, robot, guard, ctrl


def _ramp_up(k, target):
    """The guard's torque k cycles after torque control started: 0 first, then one rate step per cycle."""
    return np.sign(target) * np.minimum(np.maximum(k, 0) * GUARD_STEP, abs(target))


def test_robot_paced_tag_comes_from_the_robots_time_not_a_cycle_count():
    """The robot's clock starts at 7.123 s and skips 3 cycles at read 40: the controller's tags
    (round(stamp / dt) of the published stamp, the state's time) match every state; tags counted from 0,
    as a loop counter would expect them, match none."""
    loop, robot, guard, ctrl = guarded(n_steps=100, skip={40: 3})
    loop.run()
    assert loop.counters.commands_used == 100 and loop.counters.commands_stale == 0 and loop.counters.late_commands == 0
    assert loop.tag == step_of_stamp(T_ROBOT0 + 102 * DT, DT)  # the last state: robot cycle 99 + 3
    assert loop.counters.bridge_overruns == 3 and loop.counters.slipped_cycles == 3  # the robot ran 3 cycles without us

    class CountingTags(ScriptedController):  # tags its k-th answer with k, whatever the state's time
        def publish(self, k, state, republish):
            self.clock.at(self.clock.t + 100 * US, lambda: self.loop.offer_command(np.zeros(7), k))

    clock = FakeClock()
    other = CountingTags(clock)
    loop2 = BridgeLoop(PacedRobot(clock), clock, LoopConfig(timing="realtime", n_steps=100), other)
    other.loop = loop2
    loop2.run()
    assert loop2.counters.commands_used == 0 and loop2.counters.commands_stale == 100


def test_guard_as_write_filter_ramps_up_holds_then_ramps_to_zero_after_the_timeout():
    """The controller answers states 0..199 with (3, 0, 0, 0, -2, 0, 0) N·m and then dies. Written: 0 first,
    then up one rate step per cycle (from the robot's tau_J_d); held while the last command is at most
    command_timeout old (robot time; it came with state 199); then down to exactly 0 at the rate bound.
    No cycle is a lost packet (the guard holds), none aborts."""
    n, last = 400, 199
    tau = np.array([3.0, 0, 0, 0, -2.0, 0, 0])
    loop, robot, guard, ctrl = guarded(n_steps=n, tau=tau, until=last + 1)
    loop.run()
    w = np.array(robot.written)
    assert w.shape == (n, 7)
    k = np.arange(n)
    first_stale = last + int(np.floor(GUARD_TIMEOUT / (DT * 1e-9))) + 1  # 50.5 cycles after state 199: 250
    up = k <= last
    np.testing.assert_allclose(w[up], _ramp_up(k[up, None], tau), rtol=0, atol=1e-12)
    held = (k > last) & (k < first_stale)
    np.testing.assert_allclose(w[held], np.broadcast_to(tau, w[held].shape), rtol=0, atol=1e-12)
    down = k >= first_stale
    expect_down = np.sign(tau) * np.maximum(np.abs(tau) - (k[down, None] - first_stale + 1) * GUARD_STEP, 0.0)
    np.testing.assert_allclose(w[down], expect_down, rtol=0, atol=1e-12)
    assert np.all(w[first_stale + int(np.ceil(3.0 / GUARD_STEP)) - 1:] == 0.0)  # exactly 0, and stays
    assert np.all(np.abs(np.diff(w, axis=0)) <= GUARD_STEP + 1e-12)
    assert loop.counters.commands_held == n - (last + 1) and loop.counters.commands_used == last + 1
    assert loop.packets.lost == 0 and loop.error_events == [] and robot.errors() == ()
    assert guard.timed_out and guard.counters.timeouts == 1 and guard.counters.timeout_cycles == n - first_stale
    # on_written saw every write, with what was written
    assert [kk for kk, _ in ctrl.on_written_log] == list(range(n))
    np.testing.assert_array_equal(np.array([t for _, t in ctrl.on_written_log]), w)


def test_guard_timeout_runs_on_the_robots_clock_gaps_included():
    """Same controller death at state 199, but the bridge misses 40 robot cycles before read 210: the
    command is then 11 + 40 robot cycles old at state 210 (> 50.5 ms), so the ramp starts there, 40
    cycles earlier than without the gap; the gap counts as 40 bridge overruns."""
    last, gap_at, gap = 199, 210, 40
    loop, robot, guard, ctrl = guarded(n_steps=300, until=last + 1, skip={gap_at: gap})
    loop.run()
    w = np.array(robot.written)
    assert np.all(w[last + 1:gap_at, 0] == 3.0)  # held before the gap
    assert w[gap_at, 0] == pytest.approx(3.0 - GUARD_STEP, abs=1e-12)  # the first ramp step right after it
    assert loop.counters.bridge_overruns == gap and loop.packets.lost == 0 and guard.counters.timeouts == 1


def test_guard_stop_ramps_to_zero_then_the_loop_ends():
    """request_stop (SIGINT/SIGTERM or duration in fci_bridge) at state 100, the controller still answering:
    the guard ramps the torque to 0 at the rate bound and the loop ends in the cycle that wrote 0."""
    loop, robot, guard, ctrl = guarded(n_steps=0, stop_at=100)
    loop.run()
    w = np.array(robot.written)
    n_down = int(np.ceil(3.0 / GUARD_STEP))  # 3 N·m down in 0.95 N·m steps: 4 cycles
    assert len(w) == 100 + n_down and loop.k == 100 + n_down
    assert w[99, 0] == 3.0 and np.all(w[-1] == 0.0) and np.any(w[-2] != 0.0)
    assert np.all(np.abs(np.diff(w, axis=0)) <= GUARD_STEP + 1e-12)
    assert guard.at_zero and guard.counters.shutdown_cycles == n_down


def test_guard_stop_is_bounded_by_stop_timeout():
    """A stop whose ramp would take longer than stop_timeout_ns (87 N·m would need 92 cycles) ends after it."""
    loop, robot, guard, ctrl = guarded(n_steps=0, tau=(87.0, 0, 0, 0, 0, 0, 0), stop_at=150,
                                       stop_timeout_ns=10 * MS)
    loop.run()
    w = np.array(robot.written)
    assert w[149, 0] == 87.0 and 0.0 < w[-1, 0] < 87.0 and not guard.at_zero
    assert len(w) - 150 == 11  # the cycle that started the ramp plus 10 ms of robot cycles (1 per ms)


def test_lost_packet_abort_is_a_setting_the_robot_paced_face_turns_off():
    """Without a filter a silent controller's cycles are lost packets either way; the 20th in a row aborts
    only with lost_packet_abort (the simulated robot's rule; libfranka enforces its own)."""
    for abort in (True, False):
        clock = FakeClock()
        robot = PacedRobot(clock)
        ctrl = ScriptedController(clock, _silent(50, 25))
        loop = BridgeLoop(robot, clock, LoopConfig(timing="realtime", n_steps=200, lost_packet_abort=abort), ctrl)
        ctrl.loop = loop
        loop.run()
        if abort:
            assert [e["step"] for e in loop.error_events] == [50 + FCI_MAX_MISSES - 1]
            assert robot.errors() == (COMMUNICATION_CONSTRAINTS_VIOLATION,)
        else:
            assert loop.error_events == [] and robot.errors() == ()
            assert loop.packets.lost == 25 and loop.packets.max_consecutive == 25


def test_robot_paced_command_wait_is_the_deadline():
    """command_wait_ns (fci_bridge's command_wait) replaces dt − write_margin as the deadline after a read."""
    for wait_ns, late in ((300 * US, 1), (700 * US, 0)):
        clock = FakeClock()
        robot = PacedRobot(clock)
        ctrl = ScriptedController(clock, lambda k: 500 * US if k == 10 else 100 * US)
        loop = BridgeLoop(robot, clock, LoopConfig(timing="realtime", n_steps=30, command_wait_ns=wait_ns), ctrl)
        ctrl.loop = loop
        loop.run()
        assert loop.counters.late_commands == late and (robot.written[10] is None) == bool(late)


def test_the_loop_rings_are_resident_from_the_start():
    """The latency and jitter rings (200 000 int64 = 1.6 MB each) are written at construction: filling them
    later adds no resident memory (no page faults in the loop, no RSS creep a soak would read as growth).
    Measured in a fresh interpreter (a long-lived test process may hand the ring pages it already has):
    /proc/self/statm; FILL_SLACK_MB (0.2) allows for the interpreter's own small allocations."""
    import subprocess
    import sys

    code = """
import os
from adbsmc_ros.fci.bridge_loop import _Ring
def rss_mb():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
before = rss_mb()
ring = _Ring(200_000)
built = rss_mb()
for i in range(200_000):
    ring.add(i)
print(before, built, rss_mb())
"""
    FILL_SLACK_MB = 0.2
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    before, built, filled = map(float, out.stdout.split())
    assert built - before >= 0.9 * 1.6, (before, built)
    assert filled - built <= FILL_SLACK_MB, (built, filled)

def test_the_loops_diagnostics_do_no_work_over_the_rings(monkeypatch):
    """/diagnostics is published from inside the loop (every diagnostics_period): what it reads must not
    scale with the rings. np.percentile over a full jitter ring cost the loop 5–14 ms ten times a second.
    Made to fail if any percentile is computed for the loop's counters; the summary still has them."""
    import adbsmc_ros.fci.bridge_loop as bl

    loop, arm, ctrl, clock = make("realtime", n_steps=300)
    loop.run()
    summary = loop.realtime_counters()
    assert summary["jitter_p50_us"] is not None and summary["jitter_p99_us"] is not None

    def refuse(*a, **k):
        raise AssertionError("a percentile computed for the loop's own counters")

    monkeypatch.setattr(bl.np, "percentile", refuse)
    with pytest.raises(AssertionError):
        loop.realtime_counters()  # the patch is in effect
    quick = loop.realtime_counters(percentiles=False)
    assert quick["jitter_p50_us"] is None and quick["bridge_overruns"] == summary["bridge_overruns"]
    # the face's /diagnostics take exactly this call (adbsmc_ros/nodes/bridge_face.py, BridgeFace.counters)
    import inspect

    from adbsmc_ros.nodes import bridge_face

    assert "realtime_counters(percentiles=False)" in inspect.getsource(bridge_face.BridgeFace.counters)



def test_the_loops_counters_are_one_record_and_all_of_it_is_reported():
    """Issue 24: the counters are one dataclass (``loop.counters``), not loose attributes of the loop, and
    every field reaches /diagnostics or the summary through ``step_counters``/``realtime_counters``."""
    import dataclasses

    from adbsmc_ros.fci.bridge_loop import LoopCounters

    loop, arm, ctrl, clock = make(n_steps=50, latency=lambda k: None if k % 7 == 3 else 100 * US)
    loop.run()
    fields = {f.name for f in dataclasses.fields(LoopCounters)}
    assert not any(name in vars(loop) for name in fields), "a counter is a loose attribute of the loop again"
    reported = {**loop.step_counters(), **loop.realtime_counters()}
    in_ns = {"jitter_min_ns": "min_jitter_us", "jitter_max_ns": "max_jitter_us"}
    missing = {f for f in fields if in_ns.get(f, f) not in reported}
    assert not missing, f"counted but never reported: {sorted(missing)}"
    for f in fields:  # the reported value is the record's (µs for the two times)
        got = reported[in_ns.get(f, f)]
        assert got == (getattr(loop.counters, f) / 1e3 if f in in_ns else getattr(loop.counters, f)), f
    assert loop.counters.states_published == 50 and loop.counters.commands_used == 50 - len(
        [k for k in range(50) if k % 7 == 3])
