"""FCI's per-cycle torque rules as a plain object (no ROS, no MuJoCo): :class:`FciRules`.

One call per control cycle::

    out = fci.cycle(command, q, dq, tau_ext_hat)   # command: 7 torques WITHOUT gravity [N·m], or None
    if out.stopped: plant.step_braked(...)         # Idle or error: brakes hold
    else:           plant.step(out.tau_d + G(q))   # FCI adds gravity from its own model

The rules (libfranka / FCI.md): Idle until the first valid command (≤ ``first_command_tol``); the
rate rule on the command as sent (``controller_torque_discontinuity``, or clipped with
``rate_limiter``); the τ_max clamp; non-finite → ``command_not_finite``; wrong size rejected; joint
position and velocity limits; joint and cartesian reflexes (franka_ros2's default thresholds); after
any error Reflex until :meth:`FciRules.recover` (refused while a loop runs); guiding back inside the
limits. Lost packets and the success rate are the loop's (``PacketRules``, which calls :meth:`FciRules.abort`).
Nothing non-finite comes out; a compiled running cycle is held to this code by test/unit/core/test_compiled.py.
Every rule: docs/sim_bridge.md.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from adbsmc_ros.core import compiled as _compiled
from adbsmc_ros.core.params import Param, ParameterError, Params, Schema
from adbsmc_ros.core.franka_limits import FRANKA_N_JOINTS, FRANKA_TAU_MAX

__all__ = [
    "COMMUNICATION_CONSTRAINTS_VIOLATION",
    "CARTESIAN_REFLEX",
    "COMMAND_NOT_FINITE",
    "CONTROLLER_TORQUE_DISCONTINUITY",
    "ERRORS",
    "FCI_SCHEMA",
    "JOINT_POSITION_LIMITS_VIOLATION",
    "JOINT_REFLEX",
    "JOINT_VELOCITY_VIOLATION",
    "FciRules",
    "FciOutput",
    "FciState",
    "RobotMode",
]

N = FRANKA_N_JOINTS

COMMUNICATION_CONSTRAINTS_VIOLATION = "communication_constraints_violation"
CONTROLLER_TORQUE_DISCONTINUITY = "controller_torque_discontinuity"
JOINT_POSITION_LIMITS_VIOLATION = "joint_position_limits_violation"
JOINT_VELOCITY_VIOLATION = "joint_velocity_violation"
JOINT_REFLEX = "joint_reflex"
CARTESIAN_REFLEX = "cartesian_reflex"
#: not a bit of libfranka's Errors: its checkFinite throws std::invalid_argument with this message before
#: anything is sent, which ends the motion; named here so that diagnostics and summaries can show it
COMMAND_NOT_FINITE = "command_not_finite"
COMMAND_NOT_FINITE_MESSAGE = "Commanding value is infinite or NaN."
ERRORS = (
    COMMUNICATION_CONSTRAINTS_VIOLATION,
    CONTROLLER_TORQUE_DISCONTINUITY,
    JOINT_POSITION_LIMITS_VIOLATION,
    JOINT_VELOCITY_VIOLATION,
    JOINT_REFLEX,
    CARTESIAN_REFLEX,
    COMMAND_NOT_FINITE,
)
#: franka_ros2 (jazzy) default collision behaviour (nominal thresholds), see the module docstring
JOINT_REFLEX_LOWER = [25.0, 25.0, 22.0, 20.0, 19.0, 17.0, 14.0]
JOINT_REFLEX_UPPER = [35.0, 35.0, 32.0, 30.0, 29.0, 27.0, 24.0]
CARTESIAN_REFLEX_LOWER = [30.0, 30.0, 30.0, 25.0, 25.0, 25.0]
CARTESIAN_REFLEX_UPPER = [40.0, 40.0, 40.0, 35.0, 35.0, 35.0]
#: libfranka's examples (examples_common.cpp, setDefaultBehavior): lower = upper
LIBFRANKA_EXAMPLES_JOINT = [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0]
LIBFRANKA_EXAMPLES_CARTESIAN = [20.0, 20.0, 20.0, 25.0, 25.0, 25.0]


class RobotMode(Enum):
    """libfranka's ``RobotMode`` (``kOther`` … ``kAutomaticErrorRecovery``)."""

    Other = "Other"
    Idle = "Idle"
    Move = "Move"
    Guiding = "Guiding"
    Reflex = "Reflex"
    UserStopped = "UserStopped"
    AutomaticErrorRecovery = "AutomaticErrorRecovery"


FCI_SCHEMA = Schema(
    "fci",
    (
        Param("control_dt", float, 0.001, "s", "control period (FCI: 1 ms)", lo=0.0, hi=0.1, lo_open=True),
        Param("tau_max", float, list(FRANKA_TAU_MAX), "N·m", "torque bound (commands clamped); the simulated "
              "robot's at most its rated torque per joint (refused above)",
              size=N, lo=0.0, lo_open=True),
        Param("tau_rate_max", float, 1000.0, "N·m/s", "torque-rate bound per joint (the simulated robot's: "
              "at most FCI's 1000)", lo=0.0, lo_open=True),
        Param("rate_limiter", bool, False, "", "clip the torque rate instead of raising controller_torque_discontinuity"),
        Param("first_command_tol", float, 1.0, "N·m",
              "max |τ| of the first command (initial condition τ_d = 0; 1 N·m = τ̇_max · 1 ms; at most "
              "tau_rate_max · control_dt)", lo=0.0),
        Param("q_min", float, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973], "rad",
              "lower joint limits (the simulated robot's: inside its own)", size=N),
        Param("q_max", float, [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973], "rad",
              "upper joint limits (the simulated robot's: inside its own)", size=N),
        Param("dq_max", float, [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61], "rad/s", "joint speed limits (the simulated "
              "robot's: at most its rated)", size=N, lo=0.0, lo_open=True),
        Param("reflex", bool, True, "", "collision reflexes: stop on |tau_ext_hat| above reflex_upper (joint_reflex) "
              "or |O_F_ext_hat_K| above cartesian_reflex_upper (cartesian_reflex); on by default, as the robot"),
        Param("reflex_lower", float, JOINT_REFLEX_LOWER, "N·m",
              "joint contact-detection thresholds (franka_ros2 defaults)", size=N, lo=0.0),
        Param("reflex_upper", float, JOINT_REFLEX_UPPER, "N·m",
              "joint reflex thresholds (franka_ros2 defaults)", size=N, lo=0.0),
        Param("cartesian_reflex_lower", float, CARTESIAN_REFLEX_LOWER, "N, N·m",
              "cartesian contact thresholds, force x/y/z [N] then torque x/y/z [N·m] (franka_ros2 defaults)",
              size=6, lo=0.0),
        Param("cartesian_reflex_upper", float, CARTESIAN_REFLEX_UPPER, "N, N·m",
              "cartesian reflex thresholds, force x/y/z [N] then torque x/y/z [N·m] (franka_ros2 defaults)",
              size=6, lo=0.0),
        Param("limit_recovery_margin", float, 0.05, "rad",
              "guiding recovery: how far inside the joint limits the arm is moved back", lo=0.0, hi=0.5),
    ),
)


def resolve_fci_params(params: Params | dict | None) -> Params:
    """Validate FCI parameters, including the cross-parameter rules."""
    if isinstance(params, Params):
        params = dict(params)
    p = FCI_SCHEMA.resolve(params or {})
    if np.any(p.q_min >= p.q_max):
        raise ParameterError(f"parameters 'q_min' must be < 'q_max' per joint; got {p.q_min} and {p.q_max}")
    if np.any(p.reflex_lower > p.reflex_upper):
        raise ParameterError(
            f"parameters 'reflex_lower' must be <= 'reflex_upper' per joint; got {p.reflex_lower} and {p.reflex_upper}"
        )
    if np.any(p.cartesian_reflex_lower > p.cartesian_reflex_upper):
        raise ParameterError(
            "parameters 'cartesian_reflex_lower' must be <= 'cartesian_reflex_upper' per component; got "
            f"{p.cartesian_reflex_lower} and {p.cartesian_reflex_upper}"
        )
    if np.any(p.q_max - p.q_min <= 2.0 * p.limit_recovery_margin):
        raise ParameterError(
            f"parameter 'limit_recovery_margin' = {p.limit_recovery_margin} leaves no room inside the joint limits "
            "(needs q_max - q_min > 2 margin on every joint)"
        )
    return p


@dataclass
class FciState:
    """Everything the loop remembers between cycles (copy with :meth:`copy`)."""

    mode: RobotMode = RobotMode.Idle
    errors: tuple[str, ...] = ()
    tau_d: np.ndarray = field(default_factory=lambda: np.zeros(N))  # last torque sent to the arm [N·m]
    tau_sent: np.ndarray = field(default_factory=lambda: np.zeros(N))  # last command as sent (unclamped) [N·m]
    cycles: int = 0                  # cycles since construction
    commands_received: int = 0       # valid commands accepted (running loop)
    rejected: int = 0                # non-finite or wrong-size commands (any mode)
    clamped: int = 0                 # cycles with at least one joint clamped to tau_max
    rate_limited: int = 0            # cycles clipped by the rate limiter
    rate_limited_after_loss: int = 0  # of those, cycles right after one that reused the last torque
    reused: bool = False             # the last running cycle had no command (lost, late or rejected)

    def copy(self) -> FciState:
        return replace(self, tau_d=self.tau_d.copy(), tau_sent=self.tau_sent.copy())


@dataclass(frozen=True)
class FciOutput:
    """Result of one cycle."""

    tau_d: np.ndarray                 # torque WITHOUT gravity to apply this cycle [N·m] (zeros if stopped)
    stopped: bool                     # brakes hold: apply nothing, plant.step_braked()
    mode: RobotMode
    errors: tuple[str, ...]           # current errors (libfranka names)
    new_errors: tuple[str, ...]       # errors raised in this cycle
    command_ok: bool                  # a valid command was used this cycle
    joint_contact: np.ndarray         # |tau_ext_hat| > reflex_lower (bool, 7)
    cartesian_contact: np.ndarray     # |wrench_ext_hat| > cartesian_reflex_lower (bool, 6)
    commands_received: int
    rejected: int
    clamped: int
    rate_limited: int


_new_output = object.__new__


#: the compiled running cycle's constants, in the order of FCI_CONSTS (adbsmc_ros/fci/csrc/fci_move.h)
FCI_CONSTANTS = (("tau_max", 7), ("q_min", 7), ("q_max", 7), ("dq_max", 7), ("reflex_lower", 7), ("reflex_upper", 7),
                 ("cartesian_lower", 6), ("cartesian_upper", 6), ("dtau_max", 1), ("dtau_limit", 1))


class FciRules:
    """FCI's torque-loop rules with explicit, copyable state (:class:`FciState`)."""

    n = N

    def __init__(self, params: Params | dict | None = None):
        p = resolve_fci_params(params)
        self.params = p
        self.control_dt = p.control_dt
        self._tau_max = np.asarray(p.tau_max, float)
        self._dtau_max = p.tau_rate_max * p.control_dt
        self._q_min, self._q_max = np.asarray(p.q_min, float), np.asarray(p.q_max, float)
        self._dq_max = np.asarray(p.dq_max, float)
        self._lower, self._upper = np.asarray(p.reflex_lower, float), np.asarray(p.reflex_upper, float)
        self._c_lower = np.asarray(p.cartesian_reflex_lower, float)
        self._c_upper = np.asarray(p.cartesian_reflex_upper, float)
        self.state = FciState()
        self._kern = _compiled.load("adbsmc_ros.fci._fci_kernels")
        self.compiled = self._kern is not None
        # the kernel's constants (FCI_CONSTANTS), the rate limit as _apply_command widens it
        self._K = _compiled.pack(FCI_CONSTANTS, 0, tau_max=self._tau_max, q_min=self._q_min, q_max=self._q_max,
                                 dq_max=self._dq_max, reflex_lower=self._lower, reflex_upper=self._upper,
                                 cartesian_lower=self._c_lower, cartesian_upper=self._c_upper,
                                 dtau_max=self._dtau_max, dtau_limit=self._dtau_max * (1.0 + 1e-9))

    # -- public ---------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self.state.mode is RobotMode.Move and not self.state.errors

    def recover(self) -> tuple[bool, str]:
        """``automaticErrorRecovery()``: clear errors, back to Idle, τ_d = 0.

        Returns ``(success, message)``. Refused — ``(False, reason)``, nothing changed — while a
        control loop runs (mode Move without error), as libfranka rejects it in that mode.
        """
        s = self.state
        if self.running:
            return False, ("error recovery refused: a control loop is running (robot mode Move); stop sending "
                           "commands (or let the motion abort) first")
        before = s.errors
        s.mode = RobotMode.Idle
        s.errors = ()
        self._start_loop()
        return True, ("recovered from " + ", ".join(before)) if before else "no error to recover from"

    def guiding_target(self, q) -> np.ndarray:
        """Where guiding moves the arm: each joint clipped to [q_min + m, q_max − m] (m = limit_recovery_margin).

        Joints already inside that band stay where they are. Non-finite q is a ``ValueError``.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (N,) or not np.isfinite(q).all():
            raise ValueError(f"q must be {N} finite joint positions, got {q.tolist()}")
        m = self.params.limit_recovery_margin
        return np.clip(q, self._q_min + m, self._q_max - m)

    def inside_limits(self, q) -> bool:
        q = np.asarray(q, dtype=float)
        with np.errstate(invalid="ignore"):
            return bool(np.all((q >= self._q_min) & (q <= self._q_max)))

    def guide(self, q) -> tuple[bool, str, np.ndarray | None]:
        """Start a guiding move back inside the limits: ``(success, message, q_target)``.

        Refused while a control loop runs. On success the mode is **Guiding** (stopped, no command is
        taken) until :meth:`recover`; the caller moves the arm to ``q_target`` (the bridge moves the
        simulated arm there kinematically, as a hand would, then keeps it braked).
        """
        s = self.state
        if self.running:
            return False, "guiding refused: a control loop is running (robot mode Move)", None
        try:
            target = self.guiding_target(q)
        except ValueError as exc:
            return False, f"guiding refused: {exc}", None
        s.mode = RobotMode.Guiding
        s.tau_d[:] = 0.0
        moved = np.flatnonzero(target != np.asarray(q, float))
        text = ("moved joint(s) " + ", ".join(str(i + 1) for i in moved) + " back inside the limits") if moved.size \
            else "already inside the limits"
        return True, text + "; call error recovery to leave Guiding", target

    def reset(self) -> None:
        """Fresh state, as constructed."""
        self.state = FciState()

    def abort(self, name: str) -> None:
        """Raise error ``name`` (a libfranka error name, e.g. the loop's 20th lost packet in a row):
        the motion stops (Reflex) until :meth:`recover`, as after any other error."""
        if name not in ERRORS:
            raise ValueError(f"unknown FCI error {name!r}; known: {', '.join(ERRORS)}")
        self._error([], name)

    def cycle(self, command, q, dq, tau_ext_hat=None, wrench_ext_hat=None) -> FciOutput:
        """One control cycle; see the module docstring for the rules.

        ``tau_ext_hat``: estimated external joint torque [N·m] (7); ``wrench_ext_hat``: estimated
        external wrench O_F_ext_hat_K (force [N], torque [N·m], base frame; 6). Either may be None
        (that reflex is then not checked).
        """
        s = self.state
        if self.compiled and s.mode is RobotMode.Move and not s.errors:
            out = self._cycle_compiled(command, q, dq, tau_ext_hat, wrench_ext_hat)
            if out is not None:
                return out
        s.cycles += 1
        new: list[str] = []
        contact = np.zeros(N, dtype=bool)
        c_contact = np.zeros(6, dtype=bool)
        tau_hat = None
        if tau_ext_hat is not None:
            tau_hat = np.asarray(tau_ext_hat, dtype=float)
            if tau_hat.shape == (N,):
                with np.errstate(invalid="ignore"):
                    contact = ~(np.abs(tau_hat) <= self._lower)  # non-finite counts as contact
            else:
                raise ValueError(f"tau_ext_hat must have shape ({N},), got {tau_hat.shape}")
        w_hat = None
        if wrench_ext_hat is not None:
            w_hat = np.asarray(wrench_ext_hat, dtype=float)
            if w_hat.shape != (6,):
                raise ValueError(f"wrench_ext_hat must have shape (6,), got {w_hat.shape}")
            with np.errstate(invalid="ignore"):
                c_contact = ~(np.abs(w_hat) <= self._c_lower)
        contact = (contact, c_contact)
        valid, cmd = self._validate(command)
        first = False
        if s.errors:
            if command is not None and not valid:
                s.rejected += 1
            return self._output(True, new, False, contact)
        if cmd is not None and not valid and s.mode in (RobotMode.Idle, RobotMode.Move):
            # libfranka's checkFinite: a non-finite command ends the motion at once (not a lost packet)
            s.rejected += 1
            self._error(new, COMMAND_NOT_FINITE)
            return self._output(True, new, False, contact)
        if s.mode is RobotMode.Idle:
            if not valid:
                if command is not None:
                    s.rejected += 1
                return self._output(True, new, False, contact)
            # first command: the loop starts from τ_d = 0
            self._start_loop()
            s.mode = RobotMode.Move
            first = True
            if not self.params.rate_limiter and np.max(np.abs(cmd)) > self.params.first_command_tol:
                self._error(new, CONTROLLER_TORQUE_DISCONTINUITY)  # the motion is aborted at once
                return self._output(True, new, False, contact)
        elif s.mode is not RobotMode.Move:
            return self._output(True, new, False, contact)
        # running: state checks first (measured state of this cycle)
        self._check_state(q, dq, tau_hat, w_hat, new)
        if new:
            return self._output(True, new, False, contact)
        if valid:
            self._apply_command(cmd, new, check_rate=not first or self.params.rate_limiter)
            if new:
                return self._output(True, new, False, contact)
            s.commands_received += 1
            s.reused = False
            return self._output(False, new, True, contact)
        # no command (lost or late: PacketRules counts it) or a rejected one: reuse the last torque
        if command is not None:
            s.rejected += 1
        s.reused = True
        return self._output(False, new, False, contact)

    # -- internals ------------------------------------------------------------------------------
    _STATE_ERRORS = ((1, JOINT_POSITION_LIMITS_VIOLATION), (2, JOINT_VELOCITY_VIOLATION), (4, JOINT_REFLEX),
                     (8, CARTESIAN_REFLEX))

    def _cycle_compiled(self, command, q, dq, tau_hat, w_hat) -> FciOutput | None:
        """:meth:`cycle` of a running loop through the kernel, or None (nothing changed) when the cycle is
        not a running one with 7 finite float64 values as the command (the numpy path takes it)."""
        s = self.state
        contact, c_contact = np.empty(N, dtype=bool), np.empty(6, dtype=bool)
        code = self._kern.move(command, q, dq, tau_hat, w_hat, s.tau_sent, s.tau_d, contact, c_contact, self._K,
                               self.params.reflex, self.params.rate_limiter)
        if code < 0:
            return None
        s.cycles += 1
        if code & 31:
            new: list[str] = []
            if code & 15:  # the state checks, in _check_state's order
                for bit, name in self._STATE_ERRORS:
                    if code & bit:
                        self._error(new, name)
            else:
                self._error(new, CONTROLLER_TORQUE_DISCONTINUITY)
            return self._output(True, new, False, (contact, c_contact))
        if code & 32:
            s.rate_limited += 1
            s.rate_limited_after_loss += s.reused
        s.reused = False
        if code & 64:
            s.clamped += 1
        s.commands_received += 1
        # FciOutput(...) without the frozen dataclass's per-field object.__setattr__ (the same object)
        out = _new_output(FciOutput)
        out.__dict__.update(tau_d=s.tau_d.copy(), stopped=False, mode=s.mode, errors=s.errors, new_errors=(),
                            command_ok=True, joint_contact=contact, cartesian_contact=c_contact,
                            commands_received=s.commands_received, rejected=s.rejected, clamped=s.clamped,
                            rate_limited=s.rate_limited)
        return out

    @staticmethod
    def _validate(command):
        """(valid, cmd): cmd is the float array when it has the right shape (finite or not), else None."""
        if command is None:
            return False, None
        try:
            cmd = np.asarray(command, dtype=float)
        except (TypeError, ValueError):
            return False, None
        if cmd.shape != (N,):
            return False, None
        return bool(np.isfinite(cmd).all()), cmd

    def _apply_command(self, cmd: np.ndarray, new: list, check_rate: bool = True) -> None:
        """Rate rule on the command as sent, then the τ_max clamp."""
        s = self.state
        sent = cmd
        delta = cmd - s.tau_sent
        # tiny slack so that a step of exactly τ̇_max·dt (up to rounding) is allowed
        limit = self._dtau_max * (1.0 + 1e-9)
        if check_rate and np.any(np.abs(delta) > limit):
            if self.params.rate_limiter:
                # libfranka's limit_rate clips the commanded torque against the last commanded one
                sent = s.tau_sent + np.clip(delta, -self._dtau_max, self._dtau_max)
                s.rate_limited += 1
                s.rate_limited_after_loss += s.reused
            else:
                self._error(new, CONTROLLER_TORQUE_DISCONTINUITY)
                return
        tau = np.clip(sent, -self._tau_max, self._tau_max)
        if np.any(tau != sent):
            s.clamped += 1
        s.tau_sent[:] = sent
        s.tau_d[:] = tau

    def _check_state(self, q, dq, tau_hat, w_hat, new: list) -> None:
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        if q.shape != (N,) or dq.shape != (N,):
            raise ValueError(f"q and dq must have shape ({N},), got {q.shape} and {dq.shape}")
        with np.errstate(invalid="ignore"):
            if not np.all((q >= self._q_min) & (q <= self._q_max)):
                self._error(new, JOINT_POSITION_LIMITS_VIOLATION)
            if not np.all(np.abs(dq) <= self._dq_max):
                self._error(new, JOINT_VELOCITY_VIOLATION)
            if self.params.reflex and tau_hat is not None and not np.all(np.abs(tau_hat) <= self._upper):
                self._error(new, JOINT_REFLEX)
            if self.params.reflex and w_hat is not None and not np.all(np.abs(w_hat) <= self._c_upper):
                self._error(new, CARTESIAN_REFLEX)

    def _error(self, new: list, name: str) -> None:
        s = self.state
        new.append(name)
        if name not in s.errors:
            s.errors = s.errors + (name,)
        s.mode = RobotMode.Reflex
        s.tau_d[:] = 0.0  # nothing reaches the arm any more
        s.tau_sent[:] = 0.0

    def _start_loop(self) -> None:
        s = self.state
        s.tau_d[:] = 0.0
        s.tau_sent[:] = 0.0

    def _output(self, stopped: bool, new: list, ok: bool, contact: tuple[np.ndarray, np.ndarray]) -> FciOutput:
        s = self.state
        tau = np.zeros(N) if stopped else s.tau_d.copy()
        if not np.isfinite(tau).all():  # pragma: no cover - guarded by construction
            raise AssertionError("FciRules produced a non-finite output")
        return FciOutput(
            tau_d=tau,
            stopped=stopped,
            mode=s.mode,
            errors=s.errors,
            new_errors=tuple(new),
            command_ok=ok,
            joint_contact=contact[0],
            cartesian_contact=contact[1],
            commands_received=s.commands_received,
            rejected=s.rejected,
            clamped=s.clamped,
            rate_limited=s.rate_limited,
        )
