"""A Franka robot (FR3) through pylibfranka as a robot-paced :class:`~adbsmc_ros.fci.backend.RobotBackend`
(:class:`PylibfrankaBackend`): ``read()`` blocks until the robot's next state and fills one
:class:`~adbsmc_ros.fci.backend.RobotState` in place (with libfranka's τ_J_d, mode, success rate and
errors), ``write(tau)`` sends one cycle's torque, errors, recovery, ``finish()`` ends the motion. A
``ControlException`` ends torque control (the control object is deleted; the next ``write`` reports the
errors); states then come from ``read_once`` until ``recover()``. It holds no loop: ``fci_bridge`` drives
it with :class:`~adbsmc_ros.fci.bridge_loop.BridgeLoop`. docs/hardware.md (route B).
"""
from __future__ import annotations

import json
import os

from adbsmc_ros.fci.backend import RobotState
from adbsmc_ros.core.franka_limits import FRANKA_N_JOINTS

__all__ = ["PylibfrankaBackend", "error_names", "realtime_kernel", "resolve_realtime"]

N = FRANKA_N_JOINTS


def error_names(errors) -> list[str]:
    """libfranka's ``Errors`` as a list of names (its string form is a JSON list)."""
    try:
        names = json.loads(str(errors))
        return [str(x) for x in names] if isinstance(names, list) else []
    except (ValueError, TypeError):
        return [str(errors)] if str(errors) not in ("", "[]") else []


def realtime_kernel() -> bool:
    """True on a PREEMPT_RT kernel (``/sys/kernel/realtime`` = 1, or PREEMPT_RT in ``uname -v``)."""
    try:
        with open("/sys/kernel/realtime", encoding="ascii") as fh:
            if fh.read().strip() == "1":
                return True
    except OSError:
        pass
    return "PREEMPT_RT" in os.uname().version


def resolve_realtime(setting: str) -> str:
    if setting == "auto":
        return "enforce" if realtime_kernel() else "ignore"
    return setting


def _exception_errors(exc) -> list[str]:
    """The error names a ControlException carries (its message ends with a JSON list), else the message."""
    msg = str(exc)
    if "[" in msg:
        try:
            names = [str(x) for x in json.loads(msg[msg.rindex("["):])]
            if names:
                return names
        except ValueError:
            pass
    return [msg]


class PylibfrankaBackend:
    """One robot through pylibfranka, robot-paced: the robot is the loop's clock.

    ``start()`` starts torque control; a cycle is ``read()`` (``readOnce`` while torque control runs, else
    ``read_once``) then ``write(tau)`` (``writeOnce(Torques(tau))``, only for a state read from the current
    control session: after a recovery inside a cycle the first write waits for the next ``readOnce``).
    ``running``: torque control runs and this cycle's state came from it, without errors.
    """

    n = N
    control_dt = 0.001
    paced = True

    def __init__(self, robot_ip: str, realtime: str = "ignore", pf=None):
        if pf is None:
            import pylibfranka as pf
        self.pf = pf
        cfg = pf.RealtimeConfig.kEnforce if realtime == "enforce" else pf.RealtimeConfig.kIgnore
        self.robot = pf.Robot(robot_ip, cfg)
        self.ctl = None            # the active control object while torque control runs
        self._read_ctl = None      # the control object this cycle's state was read from (None: read_once)
        self.last_error: list[str] = []  # errors that ended torque control (kept until recovery)
        self.last_exception = ""
        self._new_errors: tuple[str, ...] = ()  # raised in read(), reported by the next write()
        self.exceptions = 0
        self.recoveries = 0
        self.hardware_id = f"franka@{robot_ip}"
        self.state = RobotState()
        self._modes: dict = {}     # RobotMode → name (no string work per cycle)

    # -- torque control -----------------------------------------------------------------------------
    @property
    def controlling(self) -> bool:
        return self.ctl is not None

    def start(self) -> None:
        self.ctl = self.robot.start_torque_control()

    def _lost_control(self, exc) -> None:
        self.ctl = None  # libfranka: delete the control object before recovery
        self.exceptions += 1
        self.last_exception = str(exc)
        self.last_error = _exception_errors(exc)

    def finish(self) -> None:
        """End the motion cleanly (last command 0 with motion_finished), then stop."""
        if self.ctl is not None:
            try:
                self.ctl.readOnce()
                tq = self.pf.Torques([0.0] * N)
                tq.motion_finished = True
                self.ctl.writeOnce(tq)
            except self.pf.ControlException as exc:
                self._lost_control(exc)
            self.ctl = None
        try:
            self.robot.stop()
        except Exception:  # noqa: BLE001 - stopping an already stopped robot
            pass

    # -- RobotBackend ---------------------------------------------------------------------------------
    def read(self) -> RobotState:
        """The state of this cycle, filled in place: blocks until it comes (``readOnce`` under torque control;
        after a ControlException there, and while stopped, ``read_once``)."""
        raw = None
        self._read_ctl = None
        if self.ctl is not None:
            try:
                raw, _period = self.ctl.readOnce()
                self._read_ctl = self.ctl
            except self.pf.ControlException as exc:
                self._lost_control(exc)
                self._new_errors = tuple(self.last_error)
        if raw is None:
            raw = self.robot.read_once()
        st = self.state
        st.q[:], st.dq[:], st.tau_J[:], st.tau_J_d[:] = raw.q, raw.dq, raw.tau_J, raw.tau_J_d
        st.time_ns = _robot_time_ns(raw)
        mode = raw.robot_mode
        name = self._modes.get(mode)
        if name is None:
            name = self._modes[mode] = str(mode).split(".")[-1]
        st.mode = name
        st.success_rate = float(raw.control_command_success_rate)
        errs = raw.current_errors
        st.errors = tuple(error_names(errs)) if errs else ()
        return st

    def write(self, tau) -> tuple[str, ...]:
        """``tau`` for this cycle (None: the robot's last received torque, τ_J_d, again); the errors this
        cycle raised (libfranka names, also those of a ControlException in this cycle's read)."""
        new, self._new_errors = self._new_errors, ()
        if self.ctl is None or self._read_ctl is not self.ctl:
            return new  # stopped, or torque control (re)started after this cycle's read: nothing to answer
        if tau is None:
            tau = self.state.tau_J_d
        try:
            self.ctl.writeOnce(self.pf.Torques([float(x) for x in tau]))
        except self.pf.ControlException as exc:
            self._lost_control(exc)
            new = new + tuple(self.last_error)
        return new

    @property
    def running(self) -> bool:
        return self.ctl is not None and self._read_ctl is self.ctl and not self.state.errors

    def mode(self) -> str:
        return self.state.mode or "Other"

    def errors(self) -> tuple[str, ...]:
        now = self.state.errors
        if self.ctl is None and self.last_error:
            return tuple(sorted(set(now) | set(self.last_error)))
        return now

    def abort(self, error: str) -> None:
        """The loop gives up on this motion: end torque control (only with ``lost_packet_abort``; fci_bridge
        leaves the lost-packet rule to the robot)."""
        self.ctl = None
        self.last_error = [error]

    def recover(self) -> tuple[bool, str]:
        """libfranka's automatic error recovery, then torque control again (the loop's filter restarts: the
        first torque is 0). Refused while torque control runs without an error, as libfranka refuses it."""
        if self.running:
            return False, "refused: torque control is running (no error to recover from)"
        before = sorted(set(self.state.errors) | set(self.last_error))
        self.ctl = None
        try:
            self.robot.automatic_error_recovery()
            self.start()
        except Exception as exc:  # noqa: BLE001 - libfranka refuses (still in a reflex, no connection)
            return False, f"error recovery failed: {exc}"
        self.recoveries += 1
        self.last_error = []
        return True, ("recovered from " + ", ".join(before)) if before else \
            "no error to recover from; torque control restarted"

    def counters(self) -> dict:
        return {"control_exceptions": self.exceptions, "recoveries": self.recoveries}


def _robot_time_ns(state) -> int:
    t = state.time
    return int(round((t.to_sec() if hasattr(t, "to_sec") else float(t)) * 1e9))
