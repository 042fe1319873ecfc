"""The FCI torque loop's timing as a plain object, :class:`BridgeLoop` — the one loop of both bridges.

Holds: the schedule (lockstep, or realtime: loop-paced by its :class:`Clock` for the simulator,
robot-paced by ``backend.read()`` for hardware), the lockstep handshake, the command deadline, the step
tag matching (the tag a state expects comes from its own time: ``step_of_stamp(state.time_ns, dt)``,
as the controller tags), FCI's lost-packet rules (:class:`PacketRules`; the 20-in-a-row abort is
``LoopConfig.lost_packet_abort``), an optional :class:`WriteFilter` between the matched command and
``backend.write`` (hardware: the command guard), a stop that lets the filter ramp to rest, and the
counters, jitter and latency of the summary. Promises: no rclpy, no wall time of its own (every rule
is a fake-clock test in ``test/unit/fci/test_fci_loop.py``).
docs/sim_bridge.md ("The bridge in three parts") and docs/ros_graph.md ("Timing modes") tell the rules.
Why ~700 lines in one module: the two schedules share one mailbox, one tag matching, one packet rule and one
stop; split apart, each rule would be read in two places (the counters already are one record,
:class:`LoopCounters`; the packet rules, :class:`PacketRules`).
"""
from __future__ import annotations

import array
import time
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from adbsmc_ros.core.params import Param, Schema
from adbsmc_ros.fci.backend import RobotBackend
from adbsmc_ros.fci.step_tag import U32, step_of_stamp
from adbsmc_ros.fci.rules import COMMUNICATION_CONSTRAINTS_VIOLATION

__all__ = ["LOOP_SCHEMA", "Clock", "WallClock", "LoopHooks", "NoHooks", "WriteFilter", "LoopConfig", "LoopStop",
           "PacketRules", "BridgeLoop"]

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
        """Publish state k (``republish``: state k again, lockstep, while its answer is missing)."""

    def command_matched(self) -> bool:
        """Lockstep start: a command publisher is matched."""

    def disturbance_ready(self, k: int):
        """Lockstep with ``wait_disturbance``: ``None`` = no disturbance publisher (nothing to wait for),
        True = the disturbance answering state k is in, False = awaited."""

    def on_errors(self, k: int, errors: tuple[str, ...]) -> None:
        """Errors raised in cycle k (for the log)."""

    # optional: ``on_written(k, state, tau)`` — called after ``backend.write(tau)`` in every cycle that wrote a
    # torque to a running robot (``tau`` is the loop's array: copy what must outlive the call)


class WriteFilter(Protocol):
    """What may be written to the robot, decided per cycle (hardware: ``CommandGuard``). With a filter the
    loop hands every command of the right size to :meth:`receive` as it arrives (whatever its tag), and
    writes what :meth:`filter` returns while the robot runs a torque loop: a cycle without its command is
    then held by the filter (``commands_held``), never a lost packet."""

    def receive(self, command: np.ndarray, t_ns: int) -> bool:
        """A command received while the latest state was the robot's ``t_ns``; False: rejected (counted by
        the filter; the loop drops it)."""

    def filter(self, command: np.ndarray | None, state) -> np.ndarray:
        """The torque to write in the cycle of ``state`` (a RobotState); ``command``: the one answering that
        state, None when none came in time."""

    def restart(self) -> None:
        """Torque control (re)started (after a successful :meth:`BridgeLoop.recover`)."""

    def shutdown(self) -> None:
        """The loop is stopping (:meth:`BridgeLoop.request_stop`): ramp to rest."""

    @property
    def at_zero(self) -> bool:
        """At rest: the stopping loop may end."""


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

    ``n_steps`` 0: run until stopped. ``timing``: ``lockstep`` or ``realtime``. ``lost_packet_abort``:
    the 20th lost packet in a row aborts the motion (the simulated robot's rule; false where the robot
    enforces its own: libfranka). ``command_wait_ns`` (robot-paced only): the command deadline after a
    state's read, None = ``control_dt_ns − write_margin_ns``. ``stop_timeout_ns``: after
    :meth:`BridgeLoop.request_stop`, the longest the write filter may take to reach rest.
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
    lost_packet_abort: bool = True
    command_wait_ns: int | None = None
    stop_timeout_ns: int = 2_000_000_000
    ring_capacity: int = 200_000
    command_source: str = "the command topic"  # for messages



@dataclass
class LoopCounters:
    """What a :class:`BridgeLoop` counted since it was built: one record, read by ``/diagnostics``, the
    summary and the tests (``loop.counters.commands_used``), never loose attributes of the loop."""

    # per step (``step()``: /diagnostics and the summary)
    states_published: int = 0  # states published for the first time
    state_republishes: int = 0  # a state published again (lockstep's republish of an unanswered state)
    commands_received: int = 0  # every command offered, whatever became of it
    commands_used: int = 0  # commands that stepped the robot in their cycle
    commands_stale: int = 0  # tagged for an older state, or superseded before use
    commands_wrong_size: int = 0
    commands_untagged: int = 0
    misses_timeout: int = 0  # lockstep: steps taken on a timeout (no command)
    commands_held: int = 0  # cycles in which the write filter held (or ramped) what the robot got
    misses_without_wait: int = 0  # lockstep: timeouts while not waiting (the controller presumed dead)
    disturbance_timeouts: int = 0
    disturbances_waited: int = 0
    bridge_overruns: int = 0  # realtime: cycles the bridge itself was late in (never a controller miss)
    # realtime only (``realtime()``)
    late_commands: int = 0
    slipped_cycles: int = 0
    resyncs: int = 0
    jitter_min_ns: int = 0  # publication jitter against the schedule, signed
    jitter_max_ns: int = 0
    jitter_early: int = 0
    jitter_over_100us: int = 0
    jitter_over_500us: int = 0

    STEP: ClassVar[tuple[str, ...]] = (
        "states_published", "state_republishes", "commands_received", "commands_used", "commands_stale",
        "commands_wrong_size", "commands_untagged", "misses_timeout", "commands_held", "misses_without_wait",
        "disturbance_timeouts", "disturbances_waited", "bridge_overruns")

    def step(self) -> dict:
        """The per-step counters, by name (what /diagnostics and the summary carry)."""
        return {name: getattr(self, name) for name in self.STEP}

    def jitter(self) -> dict:
        """The jitter counters, in µs where they are times."""
        return {"min_jitter_us": self.jitter_min_ns / 1e3, "max_jitter_us": self.jitter_max_ns / 1e3,
                "jitter_early": self.jitter_early, "jitter_over_100us": self.jitter_over_100us,
                "jitter_over_500us": self.jitter_over_500us}

    def realtime(self) -> dict:
        """The realtime counters (``overruns`` is the older name of ``bridge_overruns``)."""
        return {"overruns": self.bridge_overruns, "bridge_overruns": self.bridge_overruns,
                "slipped_cycles": self.slipped_cycles, "resyncs": self.resyncs, "late_commands": self.late_commands}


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
    """Last ``capacity`` int64 samples, in memory the loop owns from the start: the pages are written once
    here (np.zeros alone maps them lazily), so the loop takes no page fault and the process's RSS does not
    creep by 1.6 MB per ring over the first ``capacity`` cycles (what a soak would read as growth)."""

    def __init__(self, capacity: int):
        self.a = np.zeros(capacity, dtype=np.int64)
        self.a.fill(0)
        self.n = 0

    def add(self, v: int) -> None:
        self.a[self.n % self.a.shape[0]] = v
        self.n += 1

    def values(self) -> np.ndarray:
        return self.a[: min(self.n, self.a.shape[0])]


class BridgeLoop:
    """The FCI loop of a bridge; :meth:`run` until ``n_steps``, :meth:`request_stop` or :class:`LoopStop`."""

    def __init__(self, backend: RobotBackend, clock: Clock, cfg: LoopConfig, hooks: LoopHooks | None = None,
                 write_filter: WriteFilter | None = None):
        if cfg.timing not in ("lockstep", "realtime"):
            raise ValueError(f"timing must be 'lockstep' or 'realtime', got {cfg.timing!r}")
        if cfg.timing == "lockstep" and backend.paced:
            raise ValueError("lockstep needs a backend that waits for the loop (paced = False); a real robot does not")
        self.backend = backend
        self.clock = clock
        self.cfg = cfg
        self.hooks = hooks or NoHooks()
        self._on_written = getattr(self.hooks, "on_written", None)
        self.filter = write_filter
        self.n = int(backend.n)
        self.dt_ns = int(cfg.control_dt_ns)
        self.packets = PacketRules(cfg.max_consecutive_misses, cfg.success_window)
        self.log_info = lambda text: None  # the ROS face sets its logger here
        self.k = 0  # index of the latest published (or next to publish) state
        self.state = None  # the backend's RobotState of cycle k
        self.tag = U32  # step tag of the latest published state: step_of_stamp(its time_ns); none yet: -1
        self.counters = LoopCounters()  # what the loop counted (/diagnostics, the summary)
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
        self._stop_requested = False
        self._filter_told = False  # the write filter was told to shut down
        self._stop_t = None  # clock when the stop started to take effect

    # -- input (called from the ROS callbacks, inside clock.wait) -----------------------------------
    def offer_command(self, data, tag: int | None) -> None:
        """A command arrived: ``data`` n torques [N·m] (any sequence; array.array is read without a copy),
        ``tag`` the step it answers (None: untagged)."""
        t = self.clock.now_ns()
        self.counters.commands_received += 1
        if len(data) != self.n:
            self.counters.commands_wrong_size += 1
            return
        self._timeouts_in_row = 0  # the controller is alive: lockstep waits for commands again
        if self.filter is not None and not self.filter.receive(data, 0 if self.state is None else self.state.time_ns):
            return  # rejected by the filter (non-finite), counted there; the last valid command stays
        if tag is None:
            self.counters.commands_untagged += 1
            if self._unpublished:
                # state k is not published yet: the latest published state, k-1, was already stepped — an
                # untagged command now answers it, late; never one for k
                self._late(self.tag, 1, t - self._t_pub)
                self.counters.commands_stale += 1
                return
        elif self._unpublished or tag != self.tag:
            # tagged for a state already stepped (age 1 = the one stepped last), or for one not published yet
            age = ((self.tag - tag) & U32) + self._unpublished
            if 0 < age < _USED_RING:
                self._late(tag, age, (t - self._t_pub) if (age == 1 and self._unpublished)
                           else (t - self._t_pub_prev) if age == 1 else None)
            self.counters.commands_stale += 1
            return
        self._cmd[:] = np.frombuffer(data, dtype=float) if isinstance(data, array.array) else data
        if not self._cmd_ready:
            self._record_latency(t - self._t_pub)
        self._cmd_ready = True
        self._have_command = True
        self._cmd_t = t

    def _late(self, tag: int, age: int, latency_ns: int | None) -> None:
        """An answer to the state tagged ``tag``, stepped ``age`` cycles ago: late (realtime) unless that step
        had its command."""
        j = tag % _USED_RING
        if self._used[j] or self.counters.states_published < age:
            return  # a duplicate answer (or one for a state never published), not a late one
        self._used[j] = True  # counted once
        if latency_ns is not None:
            self._record_latency(latency_ns)
        if self.cfg.timing == "realtime":
            self.counters.late_commands += 1

    def _record_latency(self, dt_ns: int) -> None:
        if self.counters.states_published <= 1 and self.cfg.timing == "lockstep":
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
            if self.filter is not None:
                self.filter.restart()
        return ok, msg

    def request_stop(self) -> None:
        """End the loop at the end of a cycle (safe from a signal handler: sets a flag). With a write filter
        on a running robot the loop first lets it ramp to rest (:meth:`WriteFilter.shutdown`, until
        ``at_zero`` or ``stop_timeout_ns``)."""
        self._stop_requested = True

    def _stopped(self) -> bool:
        """A stop was requested and may take effect now."""
        f = self.filter
        if f is None or not self.backend.running:
            return True
        now = self.clock.now_ns()
        if self._stop_t is None:
            self._stop_t = now
        return f.at_zero or now - self._stop_t >= self.cfg.stop_timeout_ns

    # -- one cycle ---------------------------------------------------------------------------------
    def _publish(self, republish: bool = False) -> None:
        if not republish:
            self.state = self.backend.read() if not self.backend.paced else self.state
            self._t_pub_prev = self._t_pub
            self.tag = step_of_stamp(self.state.time_ns, self.dt_ns)  # what the controller tags its answer with
            self._t_pub = self.clock.now_ns()  # (a republish keeps it: the round trip counts from the first)
        self._unpublished = False
        self.hooks.publish(self.k, self.state, republish)
        if republish:
            self.counters.state_republishes += 1
        else:
            self.counters.states_published += 1

    def _take_command(self):
        """The command answering state k, or None; empties the mailbox."""
        if not self._cmd_ready:
            return None
        self._cmd_ready = False
        self.counters.commands_used += 1
        if self.first_command_step is None:
            self.first_command_step = self.k
            self.t_first_command_ns = self.clock.now_ns()
        self.last_command_step = self.k
        return self._cmd

    def _cycle(self, command, excused: bool = False) -> None:
        """Packet rules, the backend's cycle with the command answering state k (or None), k += 1.

        ``excused``: the bridge itself overran this cycle — a missing command is held, not lost."""
        b = self.backend
        self._used[self.tag % _USED_RING] = command is not None
        was_running = b.running
        f = self.filter
        if f is not None and was_running:
            if self._stop_requested and not self._filter_told:
                self._filter_told = True
                self._stop_t = self.clock.now_ns()
                f.shutdown()
            if command is None:
                self.counters.commands_held += 1  # the filter holds (or ramps) what the robot gets
            command = f.filter(command, self.state)
        elif command is None and self.cfg.hold_last_command and self._have_command:
            command = self._cmd  # ros2_control's forward controller: the last command is held
            self.counters.commands_held += 1
        ok = command is not None and bool(np.isfinite(command).all())
        new = ()
        # a lost packet is a missing command; a non-finite one is not lost: the robot refuses it at once
        # (FciRules raises command_not_finite), as libfranka's checkFinite ends the motion
        if command is None and not excused and was_running and self.packets.miss() and self.cfg.lost_packet_abort:
            b.abort(COMMUNICATION_CONSTRAINTS_VIOLATION)
            new = (COMMUNICATION_CONSTRAINTS_VIOLATION,)
            was_running = False
        raised = b.write(command)
        if was_running and command is not None and self._on_written is not None:
            self._on_written(self.k, self.state, command)
        if ok and b.running:
            if not was_running:
                self.packets.start()  # first command of a new loop
            self.packets.ok()
        if raised:
            new = new + tuple(raised)
        if new:
            for e in new:
                self.error_events.append({"error": e, "step": self.k, "t": self.state.time_ns * 1e-9,
                                          "last_command_step": self.last_command_step})
            self.hooks.on_errors(self.k, new)
        self.k += 1
        self._unpublished = True

    def _done(self) -> bool:
        return (self.cfg.n_steps > 0 and self.k >= self.cfg.n_steps) or (self._stop_requested and self._stopped())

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
        republish = cfg.republish_ns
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
                        self.counters.disturbance_timeouts += 1
                    else:
                        self.counters.misses_timeout += 1
                        self.counters.misses_without_wait += 1
                        # 0: a command (stale, or for a state not published yet) came in that wait(0) and reset
                        # the streak — the controller is alive, the next step waits again (even with
                        # max_consecutive_misses = 1); otherwise one more step without a command
                        if self._timeouts_in_row:
                            self._timeouts_in_row += 1
            elif not ready:
                t0 = now_ns()
                deadline = t0 + timeout
                # state k again every republish_ns while its answer is missing: over best-effort links a lost
                # state, command or disturbance is recovered (the controller and the injector answer a repeated
                # state with the same answer; the recorder skips the byte-identical repeat)
                next_re = t0 + republish if republish > 0 else deadline
                while not ready:
                    now = now_ns()
                    remaining = deadline - now
                    if remaining <= 0:
                        if self._cmd_ready:
                            self.counters.disturbance_timeouts += 1
                        else:
                            self.counters.misses_timeout += 1
                            self._timeouts_in_row += 1
                        break
                    if now >= next_re:
                        self._publish(republish=True)
                        next_re = now + republish
                    wait(min(remaining, next_re - now))
                    ready = self._inputs_ready()
            if ready and self._dist_gated:
                self.counters.disturbances_waited += 1
            self._cycle(self._take_command())
            if self._done():
                return
            self._publish()

    def _jitter(self, jitter: int) -> None:
        self._jit.add(jitter)
        if jitter < self.counters.jitter_min_ns:
            self.counters.jitter_min_ns = jitter
        if jitter > self.counters.jitter_max_ns:
            self.counters.jitter_max_ns = jitter
        if jitter < 0:
            self.counters.jitter_early += 1
        elif jitter > 100_000:
            self.counters.jitter_over_100us += 1
            if jitter > 500_000:
                self.counters.jitter_over_500us += 1

    def _run_realtime(self) -> None:
        cfg, clk = self.cfg, self.clock
        dt = self.dt_ns
        now_ns, wait = clk.now_ns, clk.wait
        busy = cfg.busy_wait_ns
        margin = cfg.overrun_margin_ns
        paced = self.backend.paced
        # how long after T_k the command answering state k may come: the next cycle's start (the simulator);
        # robot-paced, the write must reach the robot within its cycle (or the face's command_wait)
        span = dt if not paced else cfg.command_wait_ns if cfg.command_wait_ns is not None else dt - cfg.write_margin_ns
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
                        self.counters.bridge_overruns += gap
                        self.counters.slipped_cycles += gap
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
                    self.counters.bridge_overruns += 1
                    self.counters.slipped_cycles += late // dt
                    self.counters.resyncs += 1
                    t_due = now
            self._publish()
            deadline = t_due + span
            # -- collect the command answering state k until the deadline
            while not self._cmd_ready:
                remaining = deadline - now_ns()
                if remaining <= 0:
                    break
                wait(remaining)
            excused = False
            t_end = now_ns()
            if t_end - deadline >= margin:
                # woke up well after the deadline: the bridge did not run, not the controller; take what came.
                # (Robot-paced, the robot's clock counts the cycles it ran without us, at the next read.)
                excused = True
                if not paced:
                    self.counters.bridge_overruns += 1
                if not self._cmd_ready:
                    wait(0)
            elif self._cmd_ready and self._cmd_t > deadline:
                self._cmd_ready = False  # received after the deadline: lost for FCI
                self.counters.late_commands += 1
            self._cycle(self._take_command(), excused=excused)
            if self._done():
                return
            if paced:
                wait(0)  # what came in after the deadline (a late answer, a service call), before read() blocks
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

    def jitter_stats(self, percentiles: bool = True) -> dict:
        """Jitter counters; with ``percentiles`` also p50/p99 over the ring — 2 × np.percentile of up to
        ``ring_capacity`` values, ~5–14 ms: for the summary, never from inside the loop (/diagnostics)."""
        out = self.counters.jitter()
        out["jitter_p50_us"] = out["jitter_p99_us"] = None
        v = self._jit.values() if percentiles else self._jit.values()[:0]
        if v.size:
            jit = v * 1e-3
            out["jitter_p50_us"] = float(np.percentile(jit, 50))
            out["jitter_p99_us"] = float(np.percentile(jit, 99))
        return out

    def step_counters(self) -> dict:
        """The loop's per-step counters, shared by /diagnostics and the summary."""
        return self.counters.step()

    def realtime_counters(self, percentiles: bool = True) -> dict:
        """The realtime counters; ``percentiles`` False (the loop's own /diagnostics) leaves the jitter
        percentiles out (None) — computing them took the loop 5–14 ms every diagnostics period once the
        ring filled, i.e. a burst of bridge overruns ten times a second."""
        return {**self.counters.realtime(), **self.jitter_stats(percentiles)}

    def fci_counters(self) -> dict:
        """The robot's counters plus the packet rules' (lost, consecutive_misses)."""
        return {**self.backend.counters(), "lost": int(self.packets.lost),
                "consecutive_misses": int(self.packets.consecutive)}
