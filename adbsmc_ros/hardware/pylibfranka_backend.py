"""A Franka robot (FR3) through pylibfranka as a robot-paced
:class:`~adbsmc_ros.fci.backend.RobotBackend`: read the state (blocks until the robot's cycle), write
one cycle's torque, errors, recovery. docs/hardware.md.
"""
from __future__ import annotations

import json
import os
import numpy as np
N = 7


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


class PylibfrankaBackend:
    """One robot through pylibfranka: read the state, apply a torque for one cycle, errors, recovery.

    ``read_raw()`` → the libfranka RobotState of this cycle (``readOnce`` while torque control runs,
    else ``read_once``; None when torque control just ended); ``apply(tau)`` → ``writeOnce(Torques(tau))``;
    a ``ControlException`` from either ends torque control, deletes the control object and is kept in
    :attr:`last_error` (names); ``recover()`` → ``automatic_error_recovery()`` then
    ``start_torque_control()``; ``finish()`` ends the motion (``motion_finished``) and stops the robot.

    It is also a robot-paced :class:`sim_bridge.backend.RobotBackend` (``read()`` → a
    :class:`~sim_bridge.backend.RobotState` filled in place, ``write(tau)`` → the errors that cycle
    raised, ``running``, ``mode()``, ``errors()``, ``abort()``, ``counters()``), the interface the FCI
    loop of ``mujoco_bridge`` drives; ``fci_bridge`` runs its own robot-paced loop over ``read_raw`` /
    ``apply`` because it needs the raw state (``tau_J_d``, the success rate, the mode).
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
        self.ctl = None
        self.last_error: list[str] = []
        self.last_exception = ""
        self.exceptions = 0
        self.recoveries = 0
        self.hardware_id = f"franka@{robot_ip}"
        self.raw = None
        from adbsmc_ros.fci.backend import RobotState

        self.state = RobotState()

    @property
    def controlling(self) -> bool:
        return self.ctl is not None

    def start(self) -> None:
        self.ctl = self.robot.start_torque_control()

    def _lost_control(self, exc) -> None:
        self.ctl = None  # libfranka: delete the control object before recovery
        self.exceptions += 1
        self.last_exception = str(exc)
        msg = str(exc)
        names = []
        if "[" in msg:
            try:
                names = [str(x) for x in json.loads(msg[msg.rindex("["):])]
            except ValueError:
                names = []
        self.last_error = names or [msg]

    def read_raw(self):
        """The libfranka state of this cycle, or None when torque control just ended with an exception."""
        if self.ctl is None:
            self.raw = self.robot.read_once()
            return self.raw
        try:
            state, _period = self.ctl.readOnce()
        except self.pf.ControlException as exc:
            self._lost_control(exc)
            return None
        self.raw = state
        return state

    # -- RobotBackend (sim_bridge.backend) ---------------------------------------------------------
    def read(self):
        """RobotBackend.read: the state of this cycle as a RobotState (filled in place); after a
        ControlException the robot's state read with ``read_once``."""
        raw = self.read_raw()
        if raw is None:
            raw = self.read_raw()
        st = self.state
        st.q[:], st.dq[:], st.tau_J[:] = raw.q, raw.dq, raw.tau_J
        st.time_ns = _robot_time_ns(raw)
        return st

    def write(self, tau) -> tuple[str, ...]:
        """RobotBackend.write: ``tau`` for this cycle (None: the last torque, as the robot would
        reuse it); the errors it raised (libfranka names)."""
        if tau is None:
            tau = self.raw.tau_J_d if self.raw is not None else np.zeros(N)
        before = self.exceptions
        self.apply(tau)
        return tuple(self.last_error) if self.exceptions > before else ()

    @property
    def running(self) -> bool:
        return self.ctl is not None and not self.errors()

    def mode(self) -> str:
        return "Other" if self.raw is None else str(self.raw.robot_mode).split(".")[-1]

    def errors(self) -> tuple[str, ...]:
        now = error_names(self.raw.current_errors) if self.raw is not None else []
        return tuple(sorted(set(now) | (set(self.last_error) if self.ctl is None else set())))

    def abort(self, error: str) -> None:
        """The loop gives up on this motion: end torque control (the robot's own rules judged the rest)."""
        self.ctl = None
        self.last_error = [error]

    def counters(self) -> dict:
        return {"control_exceptions": self.exceptions, "recoveries": self.recoveries}

    def apply(self, tau) -> bool:
        if self.ctl is None:
            return False
        try:
            self.ctl.writeOnce(self.pf.Torques([float(x) for x in tau]))
            return True
        except self.pf.ControlException as exc:
            self._lost_control(exc)
            return False

    def recover(self) -> None:
        self.ctl = None
        self.robot.automatic_error_recovery()
        self.recoveries += 1
        self.start()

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


def _robot_time_ns(state) -> int:
    t = state.time
    return int(round((t.to_sec() if hasattr(t, "to_sec") else float(t)) * 1e9))
