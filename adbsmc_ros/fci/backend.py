"""The robot behind a bridge: :class:`RobotBackend`, the one small interface the FCI loop
(:class:`~adbsmc_ros.fci.bridge_loop.BridgeLoop`) drives once per 1 ms cycle — ``read()`` the state,
``write(tau or None)`` one cycle's torque, mode, errors, abort, recovery, counters — and
:class:`RobotState`, the state a backend fills in place every read (no allocation per cycle).

Two kinds: loop-paced (``paced = False``: the simulator, ``write`` advances it one period; the loop owns
the clock) and robot-paced (``paced = True``: hardware, ``read`` blocks until the robot's next cycle;
the robot is the clock and enforces its own rules). What only a simulator has is :class:`SimInputs`.
When is the loop's, what the robot does with a torque is the backend's. docs/sim_bridge.md ("The bridge
in three parts"), docs/hardware.md (the pylibfranka backend).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["RobotState", "RobotBackend", "SimInputs"]


@dataclass
class RobotState:
    """The robot state of one cycle. A backend fills ONE instance in place every :meth:`RobotBackend.read`
    (no allocation per cycle); copy what must outlive the cycle.

    ``q`` [rad], ``dq`` [rad/s], ``tau_J`` measured link-side torque [N·m] (7 each); ``time_ns`` the
    robot's time of this state [ns] (simulator: k·control_dt; libfranka: ``RobotState.time``) — the
    states' stamps, the step tag a state expects and a robot-paced loop's missed cycles come from it.

    What a real robot reports besides (libfranka's ``RobotState``; a backend that has no such report
    leaves the defaults): ``tau_J_d`` the last torque the robot received [N·m] (what the command guard
    rate-limits against), ``mode`` libfranka's ``RobotMode`` name ('' = not reported), ``success_rate``
    its ``control_command_success_rate`` (NaN = not reported: the loop's own packet rules give it),
    ``errors`` its current error names.
    """

    q: np.ndarray = field(default_factory=lambda: np.zeros(7))
    dq: np.ndarray = field(default_factory=lambda: np.zeros(7))
    tau_J: np.ndarray = field(default_factory=lambda: np.zeros(7))
    time_ns: int = 0
    tau_J_d: np.ndarray = field(default_factory=lambda: np.zeros(7))
    mode: str = ""
    success_rate: float = float("nan")
    errors: tuple[str, ...] = ()


@runtime_checkable
class RobotBackend(Protocol):
    """What the FCI loop needs from a robot (one cycle: ``read()``, the loop's wait for the command, ``write()``).

    Attributes: ``n`` (joints, 7), ``control_dt`` [s], ``paced`` (``read`` blocks until the robot's
    next cycle), ``hardware_id`` (for /diagnostics).
    """

    n: int
    control_dt: float
    paced: bool
    hardware_id: str

    def read(self) -> RobotState:
        """The state of the current cycle (before this cycle's torque); robot-paced: blocks until it comes."""

    def write(self, tau: np.ndarray | None) -> tuple[str, ...]:
        """Apply ``tau`` [N·m, without gravity] for one cycle (``None``: reuse the last torque, the robot's
        lost-packet rule; an invalid one is rejected by the robot and likewise reused). Returns the errors
        this cycle raised (libfranka names; ``()`` almost always — no allocation)."""

    @property
    def running(self) -> bool:
        """A torque loop runs (mode Move, no error): a cycle without a command is a lost packet."""

    def mode(self) -> str:
        """libfranka's robot mode name: Idle, Move, Reflex, …"""

    def errors(self) -> tuple[str, ...]:
        """Current errors (libfranka names), ``()`` when none."""

    def abort(self, error: str) -> None:
        """Stop the motion with ``error`` raised by the loop (its 20th lost packet in a row:
        ``communication_constraints_violation``); the robot stays stopped until :meth:`recover`."""

    def recover(self) -> tuple[bool, str]:
        """libfranka's automatic error recovery: clear the errors, back to Idle; the next command starts
        a new loop (first-command rule included). Returns ``(success, message)``: refused while a
        control loop runs (as libfranka), with the reason."""

    def counters(self) -> dict:
        """The robot side's counters (JSON-ready ints), for /diagnostics and the summary."""


@runtime_checkable
class SimInputs(Protocol):
    """What a simulated robot adds: disturbance inputs and the ground truth of what they did."""

    def set_disturbance_torque(self, tau: np.ndarray | None) -> None:
        """Joint torques [N·m] added to the plant from the next cycle on, held until replaced (None: none)."""

    def set_disturbance_wrench(self, wrench) -> None:
        """``(body, force[3] N, torque[3] N·m)`` in the world frame at the body's origin, held; None: none."""

    def external_torque_truth(self) -> np.ndarray:
        """Joint-space external torque applied over the last cycle [N·m] (incl. Jᵀ·wrench and contacts)."""

    def body_names(self) -> set[str]:
        """Bodies a wrench may act on."""
