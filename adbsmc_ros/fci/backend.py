"""The robot behind a bridge: one small interface, :class:`RobotBackend`, that the FCI loop
(:mod:`adbsmc_ros.fci.bridge_loop`) drives once per 1 ms cycle and the ROS face (:mod:`sim_bridge.mujoco_bridge`)
reports from.

One cycle, as the loop runs it::

    state = backend.read()               # the robot's state of cycle k (q, dq, tau_J, time)
    ... publish state k, wait for the command answering it (the loop's schedule and deadlines) ...
    new_errors = backend.write(tau)      # apply tau [N·m, without gravity] for this one cycle;
                                         # tau None: no command in time, the robot reuses the last torque

Everything about *when* is the loop's (schedule, deadlines, which cycle is a lost packet, the 20-miss
rule, the success rate); everything about *what the robot does with a torque* is the backend's
(gravity, clamps, rate and limit checks, reflexes, modes, errors, recovery).

Two kinds of backend:

* **loop-paced** (``paced = False``, the simulator): ``read()`` returns at once, ``write()`` advances the
  robot by exactly one control period (the MuJoCo plant steps); the loop owns the clock — a wall-clock
  1 kHz schedule (realtime) or none at all (lockstep: the next cycle starts when the command is in).
  :class:`sim_bridge.mujoco_backend.MujocoBackend` is the MuJoCo Panda behind :mod:`adbsmc_ros.fci.rules`.
* **robot-paced** (``paced = True``, hardware): ``read()`` BLOCKS until the robot's next 1 ms cycle and the
  robot is the clock; ``write()`` sends the torque of that cycle and returns. On pylibfranka::

      robot = Robot(ip, RealtimeConfig.kEnforce)           # construction; __init__ of the backend
      control = robot.start_torque_control()               # on the loop's first command (start())
      read():  state, period = control.readOnce()          # blocks until the next cycle
               q, dq, tau_J, time  <- state.q, state.dq, state.tau_J, state.time
      write(tau): control.writeOnce(Torques(tau or the last torque))
      errors():   state.current_errors / a ControlException caught in read/write
      recover():  del control; robot.automatic_error_recovery()

  The robot enforces its own rules (its 20 lost packets, rate and limit checks); the backend reports
  them through ``errors()`` and the ``new_errors`` of ``write()``. Realtime only: lockstep needs a
  robot that waits, which a real one does not.

The loop asks nothing else. What only a simulator has (disturbance inputs, the external-torque truth,
the body names) is :class:`SimInputs`, used by the ROS face when the backend provides it.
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
    robot's time of this state [ns] (simulator: k·control_dt; libfranka: ``RobotState.time``) —
    robot-paced loops detect their own missed cycles from it.
    """

    q: np.ndarray = field(default_factory=lambda: np.zeros(7))
    dq: np.ndarray = field(default_factory=lambda: np.zeros(7))
    tau_J: np.ndarray = field(default_factory=lambda: np.zeros(7))
    time_ns: int = 0


@runtime_checkable
class RobotBackend(Protocol):
    """What the FCI loop needs from a robot; see the module docstring for the cycle.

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
