"""The MuJoCo Panda as a :class:`~adbsmc_ros.fci.backend.RobotBackend`: :class:`~sim_bridge.panda_plant.PandaPlant`
behind FCI's torque rules (:class:`adbsmc_ros.fci.rules.FciRules`) and a :class:`CommandDelay`, plus
:class:`~adbsmc_ros.fci.backend.SimInputs` (disturbances, the external-torque truth, bodies). Loop-paced:
``write(tau)`` is one control cycle — delay line, FCI rules on state k, gravity added, the plant stepped
one period (braked when FCI stops) — so the loop's clock (wall or lockstep) is the only clock.

The bridge's loop and the offline runner (:func:`adbsmc_ros.offline.panda.run_offline`)
drive this one object. :meth:`MujocoBackend.reset` starts a new run on the same MuJoCo model (state,
FCI rules, delay line, disturbances; friction φ1 and the delay may change), equal bit for bit to a
fresh backend. Parameters: :data:`~sim_bridge.panda_plant.PLANT_SCHEMA`, :data:`~adbsmc_ros.fci.rules.FCI_SCHEMA`
and :data:`DELAY_SCHEMA` in one flat dict (``control_dt`` shared; ``q0`` inside the FCI joint limits);
the FCI limits not given default to the robot's (:func:`robot_defaults`). docs/sim_bridge.md.
"""
from __future__ import annotations

import numpy as np

from collections import deque

from adbsmc_ros.core.params import Param, ParameterError, Schema
from adbsmc_ros.fci.backend import RobotState
from adbsmc_ros.fci.rules import FCI_SCHEMA, FciRules
from sim_bridge.panda_plant import PLANT_SCHEMA, PandaPlant

__all__ = ["MujocoBackend", "BACKEND_SCHEMAS", "DELAY_SCHEMA", "CommandDelay", "robot_defaults"]

DELAY_SCHEMA = Schema(
    "delay",
    (
        Param("command_delay_cycles", int, 0, "", "extra control cycles between a state and the command that "
              "answers it, as franka_ros2's ros2_control chain adds them (broadcaster → DDS → node → forward "
              "controller at its next update): the command for state k is applied at cycle k + this", lo=0, hi=50),
    ),
)

#: the parameter schemas this backend takes (the bridge declares them as its own)
BACKEND_SCHEMAS = {"plant": PLANT_SCHEMA, "fci": FCI_SCHEMA, "delay": DELAY_SCHEMA}


def robot_defaults(robot: str) -> dict:
    """Defaults that follow the robot: FCI's q_min, q_max, dq_max, tau_max, tau_rate_max (core/robots.py),
    the published joint names and the default wrench body (the hand / K frame). For ``panda`` these are
    the schemas' own defaults (checked by the tests)."""
    from adbsmc_ros.core.robots import ROBOTS, robot_spec
    from sim_bridge.panda_mjcf import ROBOT_MJCF

    if robot not in ROBOTS or robot not in ROBOT_MJCF:
        raise ParameterError(f"parameter 'robot' = {robot!r}: the MuJoCo plant exists for {', '.join(ROBOT_MJCF)}")
    spec = robot_spec(robot)
    return {"q_min": list(spec.q_min), "q_max": list(spec.q_max), "dq_max": list(spec.dq_max),
            "tau_max": list(spec.tau_max), "tau_rate_max": float(spec.tau_rate_max),
            "joint_names": list(spec.joint_names), "wrench_default_body": ROBOT_MJCF[robot]["hand"]}


def _check_within_robot(robot: str, fp, control_dt: float) -> None:
    """The simulated robot's FCI limits may be tighter than the real one's, never looser (ParameterError naming
    the parameter, the joint and the bound): τ_max ≤ rated, τ̇_max ≤ FCI's 1000 N·m/s, q̇_max ≤ rated, joint
    limits inside the robot's; the first command's tolerance ≤ τ̇_max · control_dt (the initial condition
    τ_d = 0 plus one cycle of the rate bound). Sources: adbsmc_ros/core/robots.py."""
    from adbsmc_ros.core.robots import check_per_joint_bound, robot_spec

    spec = robot_spec(robot)
    src = f"the {robot} robot's %s ({spec.limits_source})"
    check_per_joint_bound("tau_max", fp.tau_max, spec.tau_max, "N·m", src % "rated torque", spec.joint_names)
    check_per_joint_bound("dq_max", fp.dq_max, spec.dq_max, "rad/s", src % "rated joint speed", spec.joint_names)
    check_per_joint_bound("q_max", fp.q_max, spec.q_max, "rad", src % "upper joint limit", spec.joint_names)
    check_per_joint_bound("q_min", fp.q_min, spec.q_min, "rad", src % "lower joint limit", spec.joint_names, lower=True)
    if fp.tau_rate_max > spec.tau_rate_max:
        raise ParameterError(f"parameter 'tau_rate_max' = {fp.tau_rate_max:g} N·m/s is above FCI's torque-rate bound; "
                             f"allowed: (0, {spec.tau_rate_max:g}] N·m/s")
    if fp.first_command_tol > fp.tau_rate_max * control_dt * (1.0 + 1e-12):
        raise ParameterError(f"parameter 'first_command_tol' = {fp.first_command_tol:g} N·m is more than one cycle of "
                             f"the rate bound from τ_d = 0; allowed: [0, tau_rate_max · control_dt] = "
                             f"[0, {fp.tau_rate_max * control_dt:g}] N·m")


class CommandDelay:
    """A delay line of ``cycles`` control periods in front of the robot: ``push(tau)`` returns what the
    robot gets this cycle — the command pushed ``cycles`` calls ago (``None`` before that: no command
    yet, the robot stays Idle; a ``None`` pushed — no command in time — comes out ``cycles`` later).
    ``cycles = 0`` passes everything through unchanged."""

    def __init__(self, cycles: int):
        self.cycles = int(cycles)
        if self.cycles < 0:
            raise ParameterError(f"parameter 'command_delay_cycles' must be >= 0, got {cycles}")
        self._line: deque = deque([None] * self.cycles)

    def push(self, tau):
        if self.cycles == 0:
            return tau
        self._line.append(None if tau is None else np.array(tau, dtype=float))
        return self._line.popleft()

    def clear(self) -> None:
        self._line = deque([None] * self.cycles)


class MujocoBackend:
    """PandaPlant + FciRules behind the :class:`~adbsmc_ros.fci.backend.RobotBackend` interface (and
    :class:`~adbsmc_ros.fci.backend.SimInputs`: disturbances, the external-torque truth, bodies)."""

    paced = False
    hardware_id = "mujoco_panda"
    #: the parameters :meth:`reset` may change (none is part of the MuJoCo model); any other needs a new backend
    RESETTABLE = ("q0", "friction_phi1", "command_delay_cycles")

    def __init__(self, params: dict):
        self.plant = PandaPlant({k: params[k] for k in PLANT_SCHEMA.names if k in params})
        robot = self.plant.robot
        fci_params = {}
        if robot != "panda":  # (the Panda: the schema's defaults, which are its limits)
            self.hardware_id = f"mujoco_{robot}"
            fci_params = {k: v for k, v in robot_defaults(robot).items() if k in FCI_SCHEMA.names}
        fci_params.update({k: params[k] for k in FCI_SCHEMA.names if k in params})
        self.fci = FciRules(fci_params)
        _check_within_robot(robot, self.fci.params, float(self.plant.control_dt))
        self._check_q0(self.plant.params.q0)
        self.n = int(self.plant.n)
        self.control_dt = float(self.plant.control_dt)
        self._dt_ns = int(round(self.control_dt * 1e9))
        self.k = 0  # cycles run (the state read next is state k)
        self.state = RobotState(np.zeros(self.n), np.zeros(self.n), np.zeros(self.n), 0)
        self._tau_total = np.zeros(self.n)
        self._stopped = True  # the last cycle braked (no write yet: the robot is Idle)
        self._dist_tau = None
        self._wrench = None
        self._bodies = set(self.plant.body_names)
        self.delay = CommandDelay(int(params.get("command_delay_cycles", 0)))

    def reset(self, q0=None, friction_phi1=None, command_delay_cycles=None) -> None:
        """A new run on the same model, exactly as a freshly built backend would start it: the plant at
        rest at ``q0`` (default: its ``q0`` parameter) at time 0, the FCI rules as constructed (Idle, no
        error, counters 0), an empty delay line, no disturbance, cycle 0. ``friction_phi1`` and
        ``command_delay_cycles``, when given, replace those parameters (neither is part of the MuJoCo
        model); what is (payload, masses, armature, the robot) needs a new backend."""
        plant = self.plant
        q0 = plant.params.q0 if q0 is None else PLANT_SCHEMA["q0"].validate(q0, 7)
        self._check_q0(q0)
        if command_delay_cycles is not None:
            cycles = DELAY_SCHEMA["command_delay_cycles"].validate(command_delay_cycles, None)
        if friction_phi1 is not None:
            plant.set_friction_phi1(friction_phi1)
        if command_delay_cycles is not None:
            self.delay = CommandDelay(cycles)
        plant.reset(q0)
        self.fci.reset()
        self.delay.clear()
        self._dist_tau = self._wrench = None
        self._tau_total[:] = 0.0
        self._stopped = True
        self.k = 0

    def _check_q0(self, q0) -> None:
        fp = self.fci.params
        q0 = np.asarray(q0, float)
        bad = np.flatnonzero((q0 < fp.q_min) | (q0 > fp.q_max))
        if bad.size:
            raise ParameterError(
                f"parameter 'q0' = {q0.tolist()} is outside the joint limits at joint(s) "
                f"{', '.join(str(i + 1) for i in bad)}; allowed: [q_min, q_max] = "
                f"{list(zip(fp.q_min.tolist(), fp.q_max.tolist()))}")

    # -- RobotBackend ----------------------------------------------------------------------------
    def read(self) -> RobotState:
        st, v = self.state, self.plant._v  # (the plant's views of MjData's qpos, qvel)
        np.copyto(st.q, v[0])
        np.copyto(st.dq, v[1])
        np.copyto(st.tau_J, self.plant._tau_J)
        st.time_ns = self.k * self._dt_ns
        return st

    def write(self, tau) -> tuple[str, ...]:
        plant = self.plant
        v = plant._v
        # the state of this cycle, read in place (the FCI rules only read it; no copies per cycle)
        rec = self.fci.cycle(self.delay.push(tau), v[0], v[1], plant._tau_ext_hat, plant.wrench_ext_hat())
        self._stopped = rec.stopped
        if rec.stopped:
            plant.step_braked(tau_ext=self._dist_tau, wrench=self._wrench)
        else:
            np.add(rec.tau_d, plant._g_nom, out=self._tau_total)  # + G₀(q) of this state (gravity() without a copy)
            plant.step(self._tau_total, tau_ext=self._dist_tau, wrench=self._wrench)
        self.k += 1
        return rec.new_errors

    @property
    def running(self) -> bool:
        return self.fci.running

    def mode(self) -> str:
        return self.fci.state.mode.name

    def errors(self) -> tuple[str, ...]:
        return tuple(self.fci.state.errors)

    def abort(self, error: str) -> None:
        self.fci.abort(error)

    def recover(self) -> tuple[bool, str]:
        ok, msg = self.fci.recover()
        if ok:
            self.delay.clear()  # commands in flight before the error are not applied after it
        return ok, msg

    def guide(self) -> tuple[bool, str]:
        """The robot's guiding, as a recovery move back inside the joint limits: FciRules decides
        (refused while a loop runs; mode Guiding until recovery) and the arm is moved there
        kinematically (at rest, as a hand would leave it; brakes then hold it)."""
        ok, msg, target = self.fci.guide(self.plant.q)
        if ok:
            self.plant.move_to(target)
        return ok, msg

    def counters(self) -> dict:
        st = self.fci.state
        return {"cycles": int(st.cycles), "commands_received": int(st.commands_received),
                "rejected": int(st.rejected), "clamped": int(st.clamped), "rate_limited": int(st.rate_limited),
                "rate_limited_after_loss": int(st.rate_limited_after_loss)}

    def applied_torque(self) -> np.ndarray | None:
        """The motor torque τ_d + G₀(q) [N·m] the last :meth:`write` held over its period (the backend's
        own buffer: copy it to keep it), or None when the brakes held (Idle, error; before any write)."""
        return None if self._stopped else self._tau_total

    # -- SimInputs -------------------------------------------------------------------------------
    def set_disturbance_torque(self, tau) -> None:
        self._dist_tau = None if tau is None else np.array(tau, dtype=float)

    def set_disturbance_wrench(self, wrench) -> None:
        self._wrench = wrench

    def external_torque_truth(self) -> np.ndarray:
        return self.plant._truth

    def body_names(self) -> set[str]:
        return self._bodies

    # -- for the summary -------------------------------------------------------------------------
    def final_state(self) -> dict:
        q, dq = np.asarray(self.plant.q, float), np.asarray(self.plant.dq, float)
        tau = np.asarray(self.plant.tau_J(), float)
        return {"q": q.tolist(), "dq": dq.tolist(), "tau_J": tau.tolist()}
