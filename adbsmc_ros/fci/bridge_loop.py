"""The FCI torque loop's timing as a plain object: schedule, lockstep handshake, deadlines, lost packets.

No rclpy and no wall time of its own: :class:`BridgeLoop` runs over an injectable :class:`Clock`
(``now_ns()``, ``wait(timeout_ns)`` — the ROS face's ``wait`` spins the executor, so callbacks
run inside it), a :class:`~adbsmc_ros.fci.backend.RobotBackend` and a few :class:`LoopHooks` (publish a
state, is a command publisher matched, is the disturbance for state k in). Commands reach it through
:meth:`BridgeLoop.offer_command`, called by the ROS face's subscription callback. A test drives it
with a fake clock and a fake backend: every rule below is a unit test that never reads wall time
(``test/test_fci_loop.py``).

One cycle k (both modes)::

    state = backend.read()                   # robot-paced backend: blocks until the robot's cycle k
    publish state k                          # hooks.publish(k, state)
    wait for the command answering state k   # lockstep: until it comes (command_timeout);
                                             # realtime: until the deadline T_k + control_dt
    packets: in time → ok; none → lost packet (20 in a row: backend.abort(communication_constraints_violation))
    backend.write(command or None)           # the robot applies it for one cycle (None: the last torque)

**Lost packets** (:class:`PacketRules`): only while the backend runs a torque loop (``running``: Move, no
error); a cycle without a valid command in time is lost (a command of the right size with a non-finite
value is a lost packet too; the robot rejects it); ``max_consecutive_misses`` (20) in a row abort the
motion on exactly the 20th (before that cycle's write, so that cycle is already braked);
``control_command_success_rate`` is the share of the last ``success_window`` (100) cycles of the
running loop answered in time (over the cycles so far while fewer; 0 when no loop runs). A new loop
(first command after Idle or recovery) starts a fresh window.

**Lockstep**: before step 0, wait until a command publisher is matched, then publish state 0 every
``state_republish_period`` until the first command answering it arrives (DDS discovery may match
the controller's subscription after the first sample). Then per step: publish state k, wait for the
command for k (and, with ``wait_disturbance``, for the disturbance for k while a disturbance
publisher is matched), at most ``command_timeout``: a timeout is a lost packet. After
``max_consecutive_misses`` timeouts in a row the controller is taken as gone: steps no longer wait
(``misses_without_wait``) until any command arrives again.

**Realtime**, loop-paced (the simulator; the loop's clock is the schedule): state k is due at
T_k = T_0 + k·dt and is published at T_k — **never earlier** (a callback waking the wait early does
not publish; ``busy_wait_ns`` spins the last stretch without the executor). Its command must
arrive by the deadline T_k + dt (the next cycle's start), else the cycle is lost; the step runs as
soon as the command is in. The bridge's own lateness is never the controller's fault:

* a state published ``overrun_margin_ns`` or more after T_k is a **bridge overrun**: the schedule
  restarts there (T_k := now, the simulated robot pauses while the bridge stalls — sim time does
  not jump), so the controller still gets a full period; counted in ``bridge_overruns``, the cycles
  slipped in ``slipped_cycles``;
* a wait that woke up ``overrun_margin_ns`` or more after the deadline (the bridge, not the
  controller, was not running) makes the cycle a bridge overrun too: a command seen then is used,
  none is held without counting a lost packet.

Neither ever counts as a controller miss or towards the 20-miss rule. A command that arrives after
its deadline while the bridge was on time is **late** (counted, lost). Jitter = publication −
T_k is recorded with its sign (a negative value would be an early publication) in a ring; min, max,
p50, p99 and threshold counts go to :meth:`BridgeLoop.summary` and the diagnostics counters.

**Realtime, robot-paced** (``backend.paced``, hardware): ``read()`` blocks until the robot's next
cycle and the robot is the clock: T_k is when ``read()`` returned, jitter = T_k − (T_{k−1} + dt)
(either sign); the deadline for the command is T_k + dt − ``write_margin_ns`` (the write must
reach the robot within its cycle). A gap of more than one period in the robot's own ``time_ns``
between two reads counts the cycles in between as ``bridge_overruns`` (the robot saw them without
a packet from us: its own 20-packet rule, not ours, judges those).

**Command matching** (:meth:`BridgeLoop.offer_command`): a command tagged with step k
(``layout.dim[0].label == "step"``, ``data_offset == k mod 2³²``) answers state k; tagged for
another step: stale (dropped; tagged k−1 while k−1 ran without a command: a late answer). An untagged
command answers the latest published state. Between the step of k and the publication of state k+1
the latest published state is k, already stepped: any command then is stale (a late answer to k if
k had none) and is never used for k+1. Wrong sizes are dropped and counted.
"""
from __future__ import annotations

import array
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from adbsmc_ros.core.params import Param, Schema
from adbsmc_ros.fci.backend import RobotBackend
from adbsmc_ros.fci.step_tag import U32
from adbsmc_ros.fci.rules import COMMUNICATION_CONSTRAINTS_VIOLATION

__all__ = ["LOOP_SCHEMA", "Clock", "WallClock", "LoopHooks", "LoopConfig", "LoopStop", "PacketRules", "BridgeLoop"]

_USED_RING = 256  # late answers are recognised up to this many steps back

LOOP_SCHEMA = Schema(
    "loop",
    (
        Param("max_consecutive_misses", int, 20, "", "lost packets in a row that abort the motion "
              "(communication_constraints_violation); at most the robot's 20 (FCI.md)", lo=1, hi=20),
        Param("success_window", int, 100, "", "cycles over which control_command_success_rate is computed", lo=1),
    ),
)


class LoopStop(Exception):
    """Raised by a :class:`Clock`'s ``wait`` to end the loop (shutdown requested)."""


class Clock(Protocol):
    """Time [ns, monotonic] and a wait that lets callbacks run (``offer_command`` may be called inside)."""

    def now_ns(self) -> int:
        """Monotonic time [ns]."""

    def wait(self, timeout_ns: int) -> None:
        """Wait at most ``timeout_ns`` (≥ 0) for events; may return earlier (after a callback). May raise
        :class:`LoopStop`."""

    def sleep_until(self, t_ns: int) -> None:
        """Return at ``t_ns`` (not earlier), running no callbacks: the busy-wait before a publication."""


class WallClock:
    """``time.perf_counter_ns`` and ``time.sleep``: the loop without any event source (tests, benchmarks)."""

    now_ns = staticmethod(time.perf_counter_ns)

    @staticmethod
    def wait(timeout_ns: int) -> None:
        time.sleep(max(0, timeout_ns) * 1e-9)

    @staticmethod
    def sleep_until(t_ns: int) -> None:
        while time.perf_counter_ns() < t_ns:
            pass


class LoopHooks(Protocol):
    """What the loop asks of the ROS face."""

    def publish(self, k: int, state, republish: bool) -> None:
        """Publish state k (``republish``: state 0 again, lockstep start-up)."""

    def command_matched(self) -> bool:
        """Lockstep start: a command publisher is matched."""

    def disturbance_ready(self, k: int):
        """Lockstep with ``wait_disturbance``: ``None`` = no disturbance publisher (nothing to wait for),
        True = the disturbance answering state k is in, False = awaited."""

    def on_errors(self, k: int, errors: tuple[str, ...]) -> None:
        """Errors raised in cycle k (for the log)."""


class NoHooks:
    """Hooks of a loop without a ROS face (tests): publishes nothing, a command publisher is always
    matched, no disturbance gate."""

    def publish(self, k, state, republish):
        pass

    def command_matched(self):
        return True

    def disturbance_ready(self, k):
        return None

    def on_errors(self, k, errors):
        pass


@dataclass
class LoopConfig:
    """The loop's settings (the bridge's parameters of the same names; times in ns).

    ``n_steps`` 0: run until stopped. ``timing``: ``lockstep`` or ``realtime``.
    """

    timing: str = "lockstep"
    control_dt_ns: int = 1_000_000
    n_steps: int = 0
    command_timeout_ns: int = 500_000_000
    start_timeout_ns: int = 0
    republish_ns: int = 50_000_000
    busy_wait_ns: int = 0
    overrun_margin_ns: int = 500_000
    write_margin_ns: int = 200_000
    hold_last_command: bool = False
    wait_disturbance: bool = False
    max_consecutive_misses: int = 20
    success_window: int = 100
    ring_capacity: int = 200_000
    command_source: str = "the command topic"  # for messages


class PacketRules:
    """FCI's lost-packet rules (see the module docstring): counts, the miss streak, the success window."""

    def __init__(self, max_consecutive_misses: int = 20, success_window: int = 100):
        self.max_misses = int(max_consecutive_misses)
        self.window = np.zeros(int(success_window), dtype=bool)
        self.pos = 0
        self.fill = 0
        self.lost = 0
        self.consecutive = 0
        self.max_consecutive = 0

    def start(self) -> None:
        """A new loop (first command after Idle or recovery): streak and window cleared."""
        self.consecutive = 0
        self.window[:] = False
        self.pos = 0
        self.fill = 0

    def ok(self) -> None:
        self.consecutive = 0
        self._record(True)

    def miss(self) -> bool:
        """A lost packet; True on the ``max_consecutive_misses``-th in a row (abort)."""
        self.lost += 1
        self.consecutive += 1
        if self.consecutive > self.max_consecutive:
            self.max_consecutive = self.consecutive
        self._record(False)
        return self.consecutive >= self.max_misses

    def success_rate(self, running: bool) -> float:
        if not running or self.fill == 0:
            return 0.0
        return float(np.count_nonzero(self.window[: self.fill]) / self.fill)

    def _record(self, ok: bool) -> None:
        self.window[self.pos] = ok
        self.pos = (self.pos + 1) % self.window.size
        self.fill = min(self.fill + 1, self.window.size)


class _Ring:
    """Last ``capacity`` int64 samples."""

    def __init__(self, capacity: int):
        self.a = np.zeros(capacity, dtype=np.int64)
        self.n = 0

    def add(self, v: int) -> None:
        self.a[self.n % self.a.shape[0]] = v
        self.n += 1

    def values(self) -> np.ndarray:
        return self.a[: min(self.n, self.a.shape[0])]


class BridgeLoop:
    """The FCI loop of a bridge; :meth:`run` until ``n_steps`` (or :class:`LoopStop`)."""

    def __init__(self, backend: RobotBackend, clock: Clock, cfg: LoopConfig, hooks: LoopHooks | None = None):
        if cfg.timing not in ("lockstep", "realtime"):
            raise ValueError(f"timing must be 'lockstep' or 'realtime', got {cfg.timing!r}")
        if cfg.timing == "lockstep" and backend.paced:
            raise ValueError("lockstep needs a backend that waits for the loop (paced = False); a real robot does not")
        self.backend = backend
        self.clock = clock
        self.cfg = cfg
        self.hooks = hooks or NoHooks()
        self.n = int(backend.n)
        self.dt_ns = int(cfg.control_dt_ns)
        self.packets = PacketRules(cfg.max_consecutive_misses, cfg.success_window)
        self.log_info = lambda text: None  # the ROS face sets its logger here
        self.k = 0  # index of the latest published (or next to publish) state
        self.state = None  # the backend's RobotState of cycle k
        # counters
        self.states_published = 0
        self.state_republishes = 0
        self.commands_received = 0
        self.commands_used = 0
        self.commands_stale = 0
        self.commands_wrong_size = 0
        self.commands_untagged = 0
        self.commands_held = 0
        self.misses_timeout = 0
        self.misses_without_wait = 0
        self.disturbance_timeouts = 0
        self.disturbances_waited = 0
        self.late_commands = 0
        self.bridge_overruns = 0
        self.slipped_cycles = 0
        self.resyncs = 0
        self.jitter_min_ns = 0
        self.jitter_max_ns = 0
        self.jitter_early = 0
        self.jitter_over_100us = 0
        self.jitter_over_500us = 0
        self.first_command_step = None
        self.last_command_step = None
        self.t_first_command_ns = None
        self.error_events: list[dict] = []
        self.wall_start_ns = None
        self.wall_end_ns = None
        # command mailbox, filled by offer_command (inside clock.wait), emptied by the loop
        self._cmd = np.zeros(self.n)
        self._cmd_ready = False
        self._cmd_t = 0
        self._have_command = False
        self._timeouts_in_row = 0  # lockstep: steps in a row without a command; reset by any command received
        self._t_pub = 0  # clock of the latest state publication
        self._t_pub_prev = 0
        self._unpublished = True  # state k not published yet (k-1, the latest published, already stepped)
        self._used = np.zeros(_USED_RING, dtype=bool)  # state j % ring: stepped with its command (or late counted)
        self._dist_gated = False
        self._lat = _Ring(cfg.ring_capacity)
        self._jit = _Ring(cfg.ring_capacity)

    # -- input (called from the ROS callbacks, inside clock.wait) -----------------------------------
    def offer_command(self, data, tag: int | None) -> None:
        """A command arrived: ``data`` n torques [N·m] (any sequence; array.array is read without a copy),
        ``tag`` the step it answers (None: untagged)."""
        t = self.clock.now_ns()
        self.commands_received += 1
        if len(data) != self.n:
            self.commands_wrong_size += 1
            return
        self._timeouts_in_row = 0  # the controller is alive: lockstep waits for commands again
        if tag is None:
            self.commands_untagged += 1
            if self._unpublished:
                # state k is not published yet: the latest published state, k-1, was already stepped — an
                # untagged command now answers it, late; never one for k
                self._late(1, t - self._t_pub)
                self.commands_stale += 1
                return
        elif self._unpublished or tag != (self.k & U32):
            # tagged for a state already stepped (age 1 = k-1), or for one not published yet
            age = (self.k - tag) & U32
            if 0 < age < _USED_RING:
                self._late(age, (t - self._t_pub) if (age == 1 and self._unpublished)
                           else (t - self._t_pub_prev) if age == 1 else None)
            self.commands_stale += 1
            return
        self._cmd[:] = np.frombuffer(data, dtype=float) if isinstance(data, array.array) else data
        if not self._cmd_ready:
            self._record_latency(t - self._t_pub)
        self._cmd_ready = True
        self._have_command = True
        self._cmd_t = t

    def _late(self, age: int, latency_ns: int | None) -> None:
        """An answer to state k-age after its step ran: late (realtime) unless that step had its command."""
        j = (self.k - age) % _USED_RING
        if self._used[j] or self.states_published < age:
            return  # a duplicate answer (or one for a state never published), not a late one
        self._used[j] = True  # counted once
        if latency_ns is not None:
            self._record_latency(latency_ns)
        if self.cfg.timing == "realtime":
            self.late_commands += 1

    def _record_latency(self, dt_ns: int) -> None:
        if self.states_published <= 1 and self.cfg.timing == "lockstep":
            return  # state 0 may have been republished: its latency means nothing
        self._lat.add(dt_ns)

    # -- recovery (the ROS service) --------------------------------------------------------------
    def recover(self) -> tuple[bool, str]:
        """The backend's error recovery: ``(success, message)``; refused while a control loop runs (as
        libfranka). On success the next command starts a new loop (fresh success window)."""
        res = self.backend.recover()
        ok, msg = res if isinstance(res, tuple) else (True, "recovered")
        if ok:
            self.packets.start()
        return ok, msg

    # -- one cycle ---------------------------------------------------------------------------------
    def _publish(self, republish: bool = False) -> None:
        if not republish:
            self.state = self.backend.read() if not self.backend.paced else self.state
            self._t_pub_prev = self._t_pub
        self._t_pub = self.clock.now_ns()
        self._unpublished = False
        self.hooks.publish(self.k, self.state, republish)
        if republish:
            self.state_republishes += 1
        else:
            self.states_published += 1

    def _take_command(self):
        """The command answering state k, or None; empties the mailbox."""
        if not self._cmd_ready:
            return None
        self._cmd_ready = False
        self.commands_used += 1
        if self.first_command_step is None:
            self.first_command_step = self.k
            self.t_first_command_ns = self.clock.now_ns()
        self.last_command_step = self.k
        return self._cmd

    def _cycle(self, command, excused: bool = False) -> None:
        """Packet rules, the backend's cycle with the command answering state k (or None), k += 1.

        ``excused``: the bridge itself overran this cycle — a missing command is held, not lost."""
        b = self.backend
        self._used[self.k % _USED_RING] = command is not None
        if command is None and self.cfg.hold_last_command and self._have_command:
            command = self._cmd  # ros2_control's forward controller: the last command is held
            self.commands_held += 1
        ok = command is not None and bool(np.isfinite(command).all())
        new = ()
        # a lost packet is a missing command; a non-finite one is not lost: the robot refuses it at once
        # (FciRules raises command_not_finite), as libfranka's checkFinite ends the motion
        if command is None and not excused and b.running and self.packets.miss():
            b.abort(COMMUNICATION_CONSTRAINTS_VIOLATION)
            new = (COMMUNICATION_CONSTRAINTS_VIOLATION,)
        was_running = b.running
        raised = b.write(command)
        if ok and b.running:
            if not was_running:
                self.packets.start()  # first command of a new loop
            self.packets.ok()
        if raised:
            new = new + tuple(raised)
        if new:
            for e in new:
                self.error_events.append({"error": e, "step": self.k, "t": self.k * self.dt_ns * 1e-9,
                                          "last_command_step": self.last_command_step})
            self.hooks.on_errors(self.k, new)
        self.k += 1
        self._unpublished = True

    def _done(self) -> bool:
        return self.cfg.n_steps > 0 and self.k >= self.cfg.n_steps

    # -- main loops --------------------------------------------------------------------------------
    def run(self) -> None:
        self.wall_start_ns = self.clock.now_ns()
        try:
            if self.cfg.timing == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
        except LoopStop:
            pass
        finally:
            self.wall_end_ns = self.clock.now_ns()

    def _inputs_ready(self) -> bool:
        """Lockstep: the command for state k is in (and, with wait_disturbance, the disturbance)."""
        self._dist_gated = False
        if not self._cmd_ready:
            return False
        if not self.cfg.wait_disturbance:
            return True
        ready = self.hooks.disturbance_ready(self.k)
        if ready is None:
            return True
        self._dist_gated = True
        return ready

    def _run_lockstep(self) -> None:
        cfg, clk = self.cfg, self.clock
        t_start = clk.now_ns()
        poll = 10_000_000  # 10 ms
        while not self.hooks.command_matched():
            clk.wait(poll)
            if cfg.start_timeout_ns > 0 and clk.now_ns() - t_start > cfg.start_timeout_ns:
                raise TimeoutError(f"no publisher on {cfg.command_source} after start_timeout={cfg.start_timeout_ns * 1e-9:g} s")
        self.log_info("command publisher matched; publishing state 0 until the first command")
        self._publish()
        next_re = clk.now_ns() + cfg.republish_ns
        while not self._inputs_ready():
            now = clk.now_ns()
            if now >= next_re:
                self._publish(republish=True)
                next_re = now + cfg.republish_ns
            if cfg.start_timeout_ns > 0 and now - t_start > cfg.start_timeout_ns:
                raise TimeoutError(f"no command on {cfg.command_source} after start_timeout={cfg.start_timeout_ns * 1e-9:g} s")
            clk.wait(max(0, min(poll, next_re - now)))
        self.log_info("first command received; lockstep running")
        timeout = cfg.command_timeout_ns
        gone_after = cfg.max_consecutive_misses
        now_ns, wait = clk.now_ns, clk.wait
        while True:
            ready = self._inputs_ready()
            if not ready and self._timeouts_in_row >= gone_after:
                # max_consecutive_misses steps in a row without a command: the controller is gone and the robot
                # stopped; run the remaining steps without waiting, still taking whatever arrived, until any
                # command arrives again
                wait(0)
                ready = self._inputs_ready()
                if not ready:
                    if self._cmd_ready:
                        self.disturbance_timeouts += 1
                    else:  # (a stale command reset _timeouts_in_row: the next step waits again)
                        self.misses_timeout += 1
                        self.misses_without_wait += 1
                        self._timeouts_in_row += 1
            elif not ready:
                deadline = now_ns() + timeout
                while not ready:
                    remaining = deadline - now_ns()
                    if remaining <= 0:
                        if self._cmd_ready:
                            self.disturbance_timeouts += 1
                        else:
                            self.misses_timeout += 1
                            self._timeouts_in_row += 1
                        break
                    wait(remaining)
                    ready = self._inputs_ready()
            if ready and self._dist_gated:
                self.disturbances_waited += 1
            self._cycle(self._take_command())
            if self._done():
                return
            self._publish()

    def _jitter(self, jitter: int) -> None:
        self._jit.add(jitter)
        if jitter < self.jitter_min_ns:
            self.jitter_min_ns = jitter
        if jitter > self.jitter_max_ns:
            self.jitter_max_ns = jitter
        if jitter < 0:
            self.jitter_early += 1
        elif jitter > 100_000:
            self.jitter_over_100us += 1
            if jitter > 500_000:
                self.jitter_over_500us += 1

    def _run_realtime(self) -> None:
        cfg, clk = self.cfg, self.clock
        dt = self.dt_ns
        now_ns, wait = clk.now_ns, clk.wait
        busy = cfg.busy_wait_ns
        margin = cfg.overrun_margin_ns
        paced = self.backend.paced
        write_margin = cfg.write_margin_ns if paced else 0
        t_due = now_ns() + 2 * dt
        last_robot_ns = None
        while True:
            # -- state k: read (robot-paced: blocks until the robot's cycle) and publish at T_k, never earlier
            if paced:
                self.state = self.backend.read()
                now = now_ns()
                robot_ns = self.state.time_ns
                if last_robot_ns is not None:
                    self._jitter(now - t_due)
                    gap = (robot_ns - last_robot_ns) // dt - 1
                    if gap > 0:  # the robot ran cycles without hearing from us
                        self.bridge_overruns += gap
                        self.slipped_cycles += gap
                last_robot_ns = robot_ns
                t_due = now
            else:
                while True:
                    now = now_ns()
                    remaining = t_due - now
                    if remaining <= 0:
                        break
                    if remaining > busy:
                        wait(remaining - busy)
                    else:  # busy-wait without the executor (its overshoot is what busy-waiting avoids)
                        clk.sleep_until(t_due)
                late = now - t_due
                self._jitter(late)
                if late >= margin:  # the bridge itself is late: its overrun, the schedule restarts here
                    self.bridge_overruns += 1
                    self.slipped_cycles += late // dt
                    self.resyncs += 1
                    t_due = now
            self._publish()
            deadline = t_due + dt - write_margin
            # -- collect the command answering state k until the deadline
            while not self._cmd_ready:
                remaining = deadline - now_ns()
                if remaining <= 0:
                    break
                wait(remaining)
            excused = False
            t_end = now_ns()
            if t_end - deadline >= margin:
                # woke up well after the deadline: the bridge did not run, not the controller; take what came
                excused = True
                self.bridge_overruns += 1
                if not self._cmd_ready:
                    wait(0)
            elif self._cmd_ready and self._cmd_t > deadline:
                self._cmd_ready = False  # received after the deadline: lost for FCI
                self.late_commands += 1
            self._cycle(self._take_command(), excused=excused)
            if self._done():
                return
            t_due += dt

    # -- summary -----------------------------------------------------------------------------------
    def success_rate(self) -> float:
        return self.packets.success_rate(self.backend.running)

    def latency_stats(self) -> dict:
        v = self._lat.values()
        if v.size == 0:
            return {"count": 0}
        lat = v * 1e-3  # µs
        return {"count": int(self._lat.n), "p50_us": float(np.percentile(lat, 50)),
                "p99_us": float(np.percentile(lat, 99)), "max_us": float(lat.max()),
                "mean_us": float(lat.mean()), "min_us": float(lat.min())}

    def jitter_stats(self) -> dict:
        v = self._jit.values()
        out = {"min_jitter_us": self.jitter_min_ns / 1e3, "max_jitter_us": self.jitter_max_ns / 1e3,
               "jitter_p50_us": None, "jitter_p99_us": None, "jitter_early": self.jitter_early,
               "jitter_over_100us": self.jitter_over_100us, "jitter_over_500us": self.jitter_over_500us}
        if v.size:
            jit = v * 1e-3
            out["jitter_p50_us"] = float(np.percentile(jit, 50))
            out["jitter_p99_us"] = float(np.percentile(jit, 99))
        return out

    def step_counters(self) -> dict:
        """The loop's per-step counters, shared by /diagnostics and the summary."""
        return {
            "states_published": self.states_published,
            "state_republishes": self.state_republishes,
            "commands_received": self.commands_received,
            "commands_used": self.commands_used,
            "commands_stale": self.commands_stale,
            "commands_wrong_size": self.commands_wrong_size,
            "commands_untagged": self.commands_untagged,
            "misses_timeout": self.misses_timeout,
            "commands_held": self.commands_held,
            "misses_without_wait": self.misses_without_wait,
            "disturbance_timeouts": self.disturbance_timeouts,
            "disturbances_waited": self.disturbances_waited,
            "bridge_overruns": self.bridge_overruns,
        }

    def realtime_counters(self) -> dict:
        return {"overruns": self.bridge_overruns, "bridge_overruns": self.bridge_overruns,
                "slipped_cycles": self.slipped_cycles, "resyncs": self.resyncs, "late_commands": self.late_commands,
                **self.jitter_stats()}

    def fci_counters(self) -> dict:
        """The robot's counters plus the packet rules' (lost, consecutive_misses)."""
        return {**self.backend.counters(), "lost": int(self.packets.lost),
                "consecutive_misses": int(self.packets.consecutive)}
