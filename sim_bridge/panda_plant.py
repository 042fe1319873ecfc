r"""The MuJoCo Panda plant (or the FR3: parameter ``robot``), stepped like FCI's 1 kHz torque loop.

.. math::
    (M(q) + B)\,\ddot q + C(q,\dot q)\,\dot q + G(q) = \tau_{motor} - \tau_f(\dot q) + \tau_{ext}
      + J_b(q)^T w + \tau_{contact}

(SI units.) M, C, G of the URDF (identical to ``PinocchioModel``) plus an optional payload; B the rotor
inertia; τ_f Gaz et al.'s friction (assumed for the FR3 too); τ_motor = command + gravity held over the
control period (``n_substeps`` physics steps through ``qfrc_applied``); τ_ext, a world wrench w at a
body's origin, MuJoCo contacts. Readouts as the robot gives them: :meth:`~PandaPlant.tau_J`,
:meth:`~PandaPlant.tau_ext_hat`, :meth:`~PandaPlant.wrench_ext_hat`, :meth:`~PandaPlant.gravity` (the
nominal model's), :meth:`~PandaPlant.external_torque_truth`, :meth:`~PandaPlant.step_braked`. A
compiled path for the arithmetic around MuJoCo, held to this code by test/unit/core/test_compiled.py. Every
term and readout: docs/sim_bridge.md ("The plant").
"""
from __future__ import annotations

import logging
import math
import os
import sys

import numpy as np

from adbsmc_ros.core import compiled as _compiled
from adbsmc_ros.core.params import Param, ParameterError, Params, Schema

from sim_bridge.panda_mjcf import ARMATURE_FR3, ROBOT_MJCF, build_panda_mjcf

__all__ = ["GAZ_PHI1", "GAZ_PHI2", "GAZ_PHI3", "HOME_Q", "PLANT_SCHEMA", "PandaPlant", "SimulationDiverged"]

#: the substep kernel's Gaz friction constants, in the order of GAZ_CONSTS (sim_bridge/csrc/panda_plant.h)
FRICTION_CONSTANTS = (("phi2_half", 7), ("phi3", 7), ("phi1_half", 7), ("offset", 7))

_log = logging.getLogger(__name__)

HOME_Q = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
# Gaz et al., IEEE RA-L 4(4), 2019 (PANDA.md table).
GAZ_PHI1 = (0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489)
GAZ_PHI2 = (5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336)
GAZ_PHI3 = (0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526)

PLANT_SCHEMA = Schema(
    "panda_plant",
    (
        Param("robot", str, "panda", "", "the simulated arm: panda (example-robot-data URDF) or fr3 "
              "(adbsmc_ros/models/fr3.urdf; no hand, no collision geometry)", choices=tuple(ROBOT_MJCF)),
        Param("control_dt", float, 0.001, "s", "control period (FCI: 1 ms)", lo=0.0, hi=0.1, lo_open=True),
        Param("n_substeps", int, 2, "", "physics steps per control period; physics_dt = control_dt / n_substeps",
              lo=1, hi=1000),
        Param("physics_dt", float, 0.0, "s", "optional physics step; 0 = derived; must equal control_dt / n_substeps",
              lo=0.0, hi=0.1),
        Param("integrator", str, "Euler", "", "MuJoCo integrator (semi-implicit Euler or implicitfast)",
              choices=("Euler", "implicitfast")),
        Param("friction", bool, True, "", "Gaz et al. joint friction (not in the nominal model)"),
        Param("friction_phi1", float, list(GAZ_PHI1), "N·m", "friction φ1", size=7, lo=0.0),
        Param("friction_phi2", float, list(GAZ_PHI2), "s/rad", "friction φ2", size=7, lo=0.0),
        Param("friction_phi3", float, list(GAZ_PHI3), "rad/s", "friction φ3", size=7),
        Param("armature", bool, True, "", "reflected rotor inertia on the joints (a real joint has it, the "
              "nominal model does not; off, libfranka's joint-7 damping D7/M77 ~ 2200 1/s exceeds 2/dt and limit-cycles)"),
        Param("armature_values", float, list(ARMATURE_FR3), "kg·m²", "armature per joint (FR3 values via Drake)",
              size=7, lo=0.0),
        Param("joint_damping", float, 0.0, "N·m·s/rad", "viscous damping of every arm joint", lo=0.0),
        Param("payload_mass", float, 0.0, "kg", "unmodelled payload on the flange (0: none)", lo=0.0, hi=20.0),
        Param("payload_com", float, [0.0, 0.0, 0.05], "m", "payload CoM in the panda_link8 (flange) frame", size=3,
              lo=-1.0, hi=1.0),
        Param("floor", bool, True, "", "ground plane at z = 0 (arm-floor contacts)"),
        Param("self_collision", bool, False, "", "contacts between arm links"),
        Param("q0", float, list(HOME_Q), "rad", "initial joint positions (default: home)", size=7),
        Param("tau_ext_filter_hz", float, 100.0, "Hz", "cut-off of the first-order tau_ext_hat filter (at most "
              "the Nyquist frequency 0.5 / control_dt)",
              lo=0.0, lo_open=True),
        Param("max_joint_speed", float, 100.0, "rad/s", "|q̇| above this is treated as divergence",
              lo=0.0, lo_open=True),
        Param("viewer", bool, False, "", "open a passive MuJoCo viewer when a display exists"),
    ),
)


class SimulationDiverged(RuntimeError):
    """The physics produced non-finite or runaway values (the plant must be reset)."""


_WARNING_HANDLER_SET = False


def _install_warning_handler(mujoco) -> None:
    """Route MuJoCo's warnings to ``logging`` (default: stdout + MUJOCO_LOG.TXT in the cwd).

    Only installed when no handler is set yet; divergence is detected from ``d.warning`` counters.
    """
    global _WARNING_HANDLER_SET
    if _WARNING_HANDLER_SET:
        return
    try:
        if mujoco.get_mju_user_warning() is None:
            mujoco.set_mju_user_warning(lambda msg: _log.warning("MuJoCo: %s", msg))
    except (AttributeError, TypeError) as exc:  # pragma: no cover - older bindings
        _log.debug("cannot install a MuJoCo warning handler: %s", exc)
    _WARNING_HANDLER_SET = True


def _resolve(params) -> Params:
    if isinstance(params, Params):
        params = dict(params)
    p = PLANT_SCHEMA.resolve(params or {})
    derived = p.control_dt / p.n_substeps
    nyquist = 0.5 / p.control_dt
    if p.tau_ext_filter_hz > nyquist:
        raise ParameterError(f"parameter 'tau_ext_filter_hz' = {p.tau_ext_filter_hz:g} Hz is above the Nyquist frequency "
                             f"of control_dt = {p.control_dt:g} s; allowed: (0, {nyquist:g}] Hz")
    if p.physics_dt > 0.0 and abs(p.physics_dt - derived) > 1e-12 * max(p.control_dt, 1.0):
        raise ParameterError(
            f"parameter 'physics_dt' = {p.physics_dt!r} contradicts control_dt / n_substeps = "
            f"{p.control_dt!r} / {p.n_substeps} = {derived!r}; set one consistently or leave physics_dt = 0"
        )
    return p.replace(physics_dt=derived)


class PandaPlant:
    """MuJoCo Panda, 7 torque-driven joints, stepped one control period at a time.

    See the module docstring for the equation, the readouts and the documented choices.
    ``params``: a dict or :class:`Params` of :data:`PLANT_SCHEMA` (unknown names are errors).
    """

    n = 7

    def __init__(self, params: Params | dict | None = None):
        import mujoco

        self._mj = mujoco
        _install_warning_handler(mujoco)
        p = _resolve(params)
        self.params = p
        self.control_dt = p.control_dt
        self.n_substeps = p.n_substeps
        self.physics_dt = p.physics_dt
        armature = np.asarray(p.armature_values) if p.armature else None
        common = {"timestep": self.physics_dt, "integrator": p.integrator, "floor": p.floor,
                  "self_collision": p.self_collision, "robot": p.robot}
        rob = ROBOT_MJCF[p.robot]
        self.robot = p.robot
        self.joint_names = tuple(rob["arm_joints"])
        self.hand_body = rob["hand"]  # the K frame of wrench_ext_hat
        self.mjcf_path = build_panda_mjcf(armature=armature, damping=p.joint_damping, payload_mass=p.payload_mass,
                                          payload_com=tuple(p.payload_com), **common)
        self.model = mujoco.MjModel.from_xml_path(self.mjcf_path)
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET  # NaN stays visible: we raise
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)  # true model at arbitrary q (M, true gravity)
        # Nominal model (what FCI's own model is): URDF only, no payload, armature, damping or friction.
        self.nominal_mjcf_path = build_panda_mjcf(armature=None, damping=0.0, payload_mass=0.0, **common)
        self.nominal_model = mujoco.MjModel.from_xml_path(self.nominal_mjcf_path)
        self._nom = mujoco.MjData(self.nominal_model)
        if self.model.nv != 7 or self.nominal_model.nv != 7:
            raise RuntimeError("the arm MJCF must have exactly 7 degrees of freedom")
        names = tuple(self.model.joint(i).name for i in range(self.model.njnt))
        if names != self.joint_names:
            raise RuntimeError(f"MJCF joint order {names} != {self.joint_names}")
        self.body_names = tuple(self.model.body(i).name for i in range(self.model.nbody))
        self._body_id = {nm: i for i, nm in enumerate(self.body_names)}

        self._set_friction(p)
        self._armature = np.array(self.model.dof_armature)
        alpha = 1.0 - math.exp(-2.0 * math.pi * p.tau_ext_filter_hz * self.control_dt)
        self._alpha = alpha
        self._max_speed = p.max_joint_speed
        self._warn_ids = (int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQPOS),
                          int(mujoco.mjtWarning.mjWARN_BADQVEL))
        # preallocated work arrays
        self._base = np.zeros(7)
        self._qfrc_w = np.zeros(7)
        self._tau_f = np.zeros(7)
        self._fric_sum = np.zeros(7)
        self._truth_sum = np.zeros(7)
        self._dq_start = np.zeros(7)
        self._ddq = np.zeros(7)
        self._rne = np.zeros(7)
        self._g_nom = np.zeros(7)
        self._tau_J = np.zeros(7)
        self._truth = np.zeros(7)
        self._tau_ext_hat = np.zeros(7)
        self._tau_ext_raw = np.zeros(7)
        self._force = np.zeros(3)
        self._torque = np.zeros(3)
        self._jac = np.zeros((6, 7))
        self._jac_lin, self._jac_ang = self._jac[:3], self._jac[3:]
        self._hand_id = mujoco.mj_name2id(self.nominal_model, mujoco.mjtObj.mjOBJ_BODY, self.hand_body)
        if self._hand_id < 0:
            raise RuntimeError(f"the nominal MJCF has no body {self.hand_body!r}")
        self._viewer = None
        self._viewer_last_sync = -1.0
        self._diverged = False
        self._kern = _compiled.load("sim_bridge._plant_kernels")
        self.compiled = self._kern is not None
        self._wrench_out = np.zeros(6)
        # views of MjData's arrays, taken once (each attribute access makes a new view, ~1 µs; the warning
        # counters' list ~25 µs): MjData's buffers live as long as it does, mj_resetData keeps them
        d, nd = self.data, self._nom
        self._v = (d.qpos, d.qvel, d.qfrc_applied, d.qfrc_constraint, d.xpos, nd.qpos, nd.qvel, nd.qacc, nd.xpos)
        self._warn_counts = d.warning.number
        self.reset()
        if p.viewer:
            self.launch_viewer()

    def _set_friction(self, p: Params) -> None:
        self._friction = bool(p.friction)
        self._phi1_half = 0.5 * np.asarray(p.friction_phi1, float)
        self._phi2_half = 0.5 * np.asarray(p.friction_phi2, float)
        self._phi3 = np.asarray(p.friction_phi3, float)
        self._fric_offset = self._phi1_half * np.tanh(self._phi2_half * self._phi3)
        # the kernel's copy of the friction terms: rebuilt with them (set_friction_phi1 on a kept plant)
        self._friction_consts = _compiled.pack(FRICTION_CONSTANTS, 0, phi2_half=self._phi2_half, phi3=self._phi3,
                                               phi1_half=self._phi1_half, offset=self._fric_offset)

    def set_friction_phi1(self, phi1) -> None:
        """Set the Gaz friction φ1 [N·m] (7) of the true plant, exactly as a plant built with it (friction
        is a torque applied per physics step, not part of the MuJoCo model: nothing is rebuilt)."""
        self.params = _resolve(self.params.replace(friction_phi1=phi1))
        self._set_friction(self.params)

    # -- state ----------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        """Joint positions [rad] (copy)."""
        return self._v[0].copy()

    @property
    def dq(self) -> np.ndarray:
        """Joint velocities [rad/s] (copy)."""
        return self._v[1].copy()

    def reset(self, q0=None, dq0=None) -> None:
        """Back to time 0 at ``q0`` (default: the ``q0`` parameter) and ``dq0`` (default 0)."""
        mj = self._mj
        q0 = self._vec(self.params.q0 if q0 is None else q0, "q0")
        dq0 = np.zeros(7) if dq0 is None else self._vec(dq0, "dq0")
        mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = dq0
        mj.mj_forward(self.model, self.data)
        self._diverged = False
        self._warn_base = [self.data.warning[i].number for i in self._warn_ids]
        self._nominal_gravity(self.data.qpos, self._g_nom)
        self._tau_J[:] = self._true_gravity(self.data.qpos)  # as if at rest, supported by the joints
        self._truth[:] = 0.0
        self._tau_ext_hat[:] = 0.0
        self._tau_ext_raw[:] = 0.0

    # -- models ---------------------------------------------------------------------------------
    def move_to(self, q) -> None:
        """Move the arm to ``q`` [rad] at rest, keeping the time (guiding by hand while the brakes are
        released, then held): q̇ = 0, readouts as at rest there (τ_J = G_true(q), τ̂_ext = 0)."""
        mj = self._mj
        q = self._vec(q, "q")
        t = self.data.time
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0
        self.data.qacc[:] = 0.0
        self.data.qacc_warmstart[:] = 0.0
        mj.mj_forward(self.model, self.data)
        self.data.time = t
        self._nominal_gravity(self.data.qpos, self._g_nom)
        self._tau_J[:] = self._true_gravity(self.data.qpos)
        self._tau_ext_hat[:] = 0.0
        self._tau_ext_raw[:] = 0.0
        self._truth[:] = 0.0

    def gravity(self, q=None) -> np.ndarray:
        """G₀(q) [N·m] of the nominal, payload-free model (what FCI adds); default: current q."""
        if q is None:
            return self._g_nom.copy()
        out = np.zeros(7)
        self._nominal_gravity(self._vec(q, "q"), out)
        return out

    def mass_matrix(self, q=None) -> np.ndarray:
        """The TRUE plant's M(q) + B [kg·m²] (payload and armature included when on); default: current q."""
        mj, d = self._mj, self._scratch
        d.qpos[:] = self.data.qpos if q is None else self._vec(q, "q")
        mj.mj_kinematics(self.model, d)
        mj.mj_comPos(self.model, d)
        mj.mj_makeM(self.model, d)
        M = np.zeros((7, 7))
        mj.mj_fullM(self.model, d, M)
        return M

    def true_gravity(self, q=None) -> np.ndarray:
        """G(q) [N·m] of the TRUE plant (payload included)."""
        return self._true_gravity(self.data.qpos if q is None else self._vec(q, "q"))

    def friction_torque(self, dq) -> np.ndarray:
        """Gaz et al. τ_f(q̇) [N·m] (zero when ``friction`` is off)."""
        dq = self._vec(dq, "dq")
        if not self._friction:
            return np.zeros(7)
        return self._phi1_half * np.tanh(self._phi2_half * (dq + self._phi3)) - self._fric_offset

    def _gravity_of(self, m, d, q, out) -> None:
        """G(q) of MuJoCo model ``m`` (scratch data ``d``) into ``out``: RNE at q̇ = 0, q̈ = 0."""
        mj = self._mj
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        mj.mj_comVel(m, d)
        mj.mj_rne(m, d, 0, out)

    def _nominal_gravity(self, q, out) -> None:
        self._gravity_of(self.nominal_model, self._nom, q, out)

    def _true_gravity(self, q) -> np.ndarray:
        out = np.zeros(7)
        self._gravity_of(self.model, self._scratch, q, out)
        return out

    # -- stepping -------------------------------------------------------------------------------
    def _vec(self, x, name: str, size: int = 7) -> np.ndarray:
        a = np.asarray(x, dtype=float)
        if a.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} must be finite, got {a}")
        return a

    def _set_wrench(self, wrench):
        if wrench is None:
            return -1
        try:
            body, force, torque = wrench
        except (TypeError, ValueError):
            raise ValueError("wrench must be (body_name, force[3], torque[3])") from None
        if body not in self._body_id:
            raise ValueError(f"wrench body '{body}' not in the model; bodies: {self.body_names}")
        self._force[:] = self._vec(force, "wrench force", 3)
        self._torque[:] = self._vec(torque, "wrench torque", 3)
        return self._body_id[body]

    def step(self, tau, tau_ext=None, wrench=None) -> None:
        """Advance one control period with ``tau`` held (zero-order hold over ``n_substeps``).

        ``tau`` — total motor torque [N·m] (7; command + gravity); ``tau_ext`` — joint-space
        disturbance [N·m] (7); ``wrench`` — ``(body_name, force[3] N, torque[3] N·m)`` in the world
        frame, applied at the body's frame origin. Raises :class:`SimulationDiverged` on
        non-finite or runaway state (then :meth:`reset` is required), ``ValueError`` on bad input.
        """
        if self._diverged:
            raise SimulationDiverged("the simulation diverged earlier; call reset()")
        if self.compiled:
            return self._step_compiled(tau, tau_ext, wrench)
        mj, m, d = self._mj, self.model, self.data
        tau = self._vec(tau, "tau")
        base = self._base
        base[:] = tau
        truth_sum = self._truth_sum
        if tau_ext is not None:
            tau_ext = self._vec(tau_ext, "tau_ext")
            base += tau_ext
            truth_sum[:] = tau_ext * self.n_substeps
        else:
            truth_sum[:] = 0.0
        bid = self._set_wrench(wrench)
        fric_sum = self._fric_sum
        fric_sum[:] = 0.0
        self._dq_start[:] = d.qvel
        qfrc_applied, qfrc_w, tau_f = d.qfrc_applied, self._qfrc_w, self._tau_f
        friction = self._friction
        for _ in range(self.n_substeps):
            mj.mj_step1(m, d)
            qfrc_applied[:] = base
            if friction:
                np.tanh(self._phi2_half * (d.qvel + self._phi3), out=tau_f)
                tau_f *= self._phi1_half
                tau_f -= self._fric_offset
                qfrc_applied -= tau_f
                fric_sum += tau_f
            if bid >= 0:
                qfrc_w[:] = 0.0
                mj.mj_applyFT(m, d, self._force, self._torque, d.xpos[bid], bid, qfrc_w)
                qfrc_applied += qfrc_w
                truth_sum += qfrc_w
            mj.mj_step2(m, d)
            truth_sum += d.qfrc_constraint
        self._check_divergence()
        inv_n = 1.0 / self.n_substeps
        ddq = self._ddq
        np.subtract(d.qvel, self._dq_start, out=ddq)
        ddq /= self.control_dt
        # τ_J = τ_motor − mean τ_f − B q̈
        tau_J = self._tau_J
        tau_J[:] = tau
        tau_J -= fric_sum * inv_n
        tau_J -= self._armature * ddq
        np.multiply(truth_sum, inv_n, out=self._truth)
        # nominal model at the end-of-period sample: G₀ (for gravity()) and M₀ q̈ + C₀ q̇ + G₀
        nm, nd = self.nominal_model, self._nom
        nd.qpos[:] = d.qpos
        nd.qvel[:] = 0.0
        mj.mj_kinematics(nm, nd)
        mj.mj_comPos(nm, nd)
        mj.mj_comVel(nm, nd)
        mj.mj_rne(nm, nd, 0, self._g_nom)
        nd.qvel[:] = d.qvel
        nd.qacc[:] = ddq
        mj.mj_comVel(nm, nd)
        mj.mj_rne(nm, nd, 1, self._rne)
        self._filter(self._rne - tau_J)
        if self._viewer is not None:
            self._maybe_sync_viewer()

    def _step_compiled(self, tau, tau_ext, wrench) -> None:
        """:meth:`step` with its arithmetic in the kernels (MuJoCo's calls as they are)."""
        mj, m, d, k = self._mj, self.model, self.data, self._kern
        qpos, qvel, qfrc_applied, qfrc_constraint, xpos, nqpos, nqvel, nqacc, _ = self._v
        ok = k.begin(tau, tau_ext, self._base, self._truth_sum, self.n_substeps, qvel, self._dq_start, self._fric_sum)
        if ok <= 0:  # not 7 finite values: converted, or a ValueError naming it
            tau = self._vec(tau, "tau")
            if tau_ext is not None:
                tau_ext = self._vec(tau_ext, "tau_ext")
            k.begin(tau, tau_ext, self._base, self._truth_sum, self.n_substeps, qvel, self._dq_start,
                    self._fric_sum)
        bid = self._set_wrench(wrench)
        base, qfrc_w, tau_f, fric_sum, F = self._base, self._qfrc_w, self._tau_f, self._fric_sum, self._friction_consts
        truth_sum, friction, substep, step1, step2 = self._truth_sum, self._friction, k.substep, mj.mj_step1, mj.mj_step2
        constraint = None  # the contact torque of the physics step before, added by the next kernel
        for _ in range(self.n_substeps):
            step1(m, d)
            substep(qvel, base, qfrc_applied, F, tau_f, fric_sum, friction, constraint, truth_sum)
            if bid >= 0:
                qfrc_w[:] = 0.0
                mj.mj_applyFT(m, d, self._force, self._torque, xpos[bid], bid, qfrc_w)
                qfrc_applied += qfrc_w
                truth_sum += qfrc_w
            step2(m, d)
            constraint = qfrc_constraint
        wc, (i0, i1, i2), (b0, b1, b2) = self._warn_counts, self._warn_ids, self._warn_base
        bad = wc[i0] != b0 or wc[i1] != b1 or wc[i2] != b2
        # (after: the last contact torque, the readouts, and the nominal model at q with q̇ = 0, q̈ set)
        if bad or not k.after(qpos, qvel, self._dq_start, self._ddq, tau, fric_sum, self._armature, self._tau_J,
                              truth_sum, self._truth, 1.0 / self.n_substeps, self.control_dt, self._max_speed,
                              qfrc_constraint, nqpos, nqvel, nqacc):
            self._check_divergence()  # raises, with the numpy path's message
            raise SimulationDiverged(f"simulation diverged at t = {d.time:.6f} s")  # pragma: no cover
        # the nominal model at the end-of-period sample: G₀ (q̇ = 0), then M₀ q̈ + C₀ q̇ + G₀
        nm, nd = self.nominal_model, self._nom
        mj.mj_kinematics(nm, nd)
        mj.mj_comPos(nm, nd)
        mj.mj_comVel(nm, nd)
        mj.mj_rne(nm, nd, 0, self._g_nom)
        np.copyto(nqvel, qvel)
        mj.mj_comVel(nm, nd)
        mj.mj_rne(nm, nd, 1, self._rne)
        k.estimate(self._rne, self._tau_J, self._tau_ext_raw, self._tau_ext_hat, self._alpha)
        if self._viewer is not None:
            self._maybe_sync_viewer()

    def step_braked(self, tau_ext=None, wrench=None) -> None:
        """One control period with the brakes holding: q kept, q̇ = 0, time advances.

        Use when FCI reports ``stopped`` (Idle or after an error). ``tau_ext``/``wrench`` are
        recorded as the applied external torque (the brakes absorb them; contacts not computed).
        """
        if self._diverged:
            raise SimulationDiverged("the simulation diverged earlier; call reset()")
        mj, m, d = self._mj, self.model, self.data
        truth = np.zeros(7) if tau_ext is None else self._vec(tau_ext, "tau_ext").copy()
        bid = self._set_wrench(wrench)
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        if bid >= 0:
            mj.mj_kinematics(m, d)
            mj.mj_comPos(m, d)
            self._qfrc_w[:] = 0.0
            mj.mj_applyFT(m, d, self._force, self._torque, d.xpos[bid], bid, self._qfrc_w)
            truth += self._qfrc_w
        d.time += self.control_dt
        self._truth[:] = truth
        self._tau_J[:] = self._true_gravity(d.qpos) - truth
        self._nominal_gravity(d.qpos, self._g_nom)
        self._filter(self._g_nom - self._tau_J)
        if self._viewer is not None:
            self._maybe_sync_viewer()

    def _filter(self, raw) -> None:
        self._tau_ext_raw[:] = raw
        self._tau_ext_hat += self._alpha * (raw - self._tau_ext_hat)

    def _check_divergence(self) -> None:
        d = self.data
        bad = [d.warning[i].number for i in self._warn_ids] != self._warn_base
        qvel = d.qvel
        if bad or not (np.isfinite(d.qpos).all() and np.isfinite(qvel).all()) or np.abs(qvel).max() > self._max_speed:
            self._diverged = True
            raise SimulationDiverged(
                f"simulation diverged at t = {d.time:.6f} s (MuJoCo instability warning: {bad}; "
                f"max |dq| = {np.abs(qvel).max()} rad/s, limit {self._max_speed}); call reset()"
            )

    # -- readouts -------------------------------------------------------------------------------
    def tau_J(self) -> np.ndarray:
        """Measured link-side joint torque [N·m]: τ_motor − τ_f − B q̈ (last period)."""
        return self._tau_J.copy()

    def external_torque_truth(self) -> np.ndarray:
        """External joint torque applied during the last period [N·m]: τ_ext + J_bᵀ w + contacts."""
        return self._truth.copy()

    def tau_ext_hat(self) -> np.ndarray:
        """Filtered model-based external-torque estimate [N·m] (like ``tau_ext_hat_filtered``)."""
        return self._tau_ext_hat.copy()

    def wrench_ext_hat(self, tau_ext_hat=None) -> np.ndarray:
        """Estimated external wrench at the hand, base frame [N, N·m] (6), like ``O_F_ext_hat_K``.

        ``F̂ = (J Jᵀ)⁻¹ J τ̂`` — the least-squares wrench at the ``panda_hand`` origin whose Jᵀ F̂ is
        closest to ``tau_ext_hat`` (default: :meth:`tau_ext_hat`), J the 6×7 Jacobian (nominal
        model, current q). Near a singularity J Jᵀ is ill-conditioned: a tiny Tikhonov term
        (1e-12 · trace/6) keeps the solve finite; its bias is ≈ 1e-12 · cond(J Jᵀ) relative.
        """
        mj, nm, nd = self._mj, self.nominal_model, self._nom
        tau = self._tau_ext_hat if tau_ext_hat is None else self._vec(tau_ext_hat, "tau_ext_hat")
        if self.compiled:  # the same calls on the cached views, the solve in the kernel
            v = self._v
            # every writer of the nominal data's qpos runs mj_kinematics and mj_comPos on it at once (step,
            # gravity, this): when it holds this q already, bit for bit, so does what mj_jac reads
            if v[5].tobytes() != v[0].tobytes():
                v[5][:] = v[0]
                mj.mj_kinematics(nm, nd)
                mj.mj_comPos(nm, nd)
            jac = self._jac
            mj.mj_jac(nm, nd, self._jac_lin, self._jac_ang, v[8][self._hand_id], self._hand_id)
            if self._kern.wrench(jac, np.ascontiguousarray(tau), self._wrench_out):
                return self._wrench_out.copy()
        nd.qpos[:] = self.data.qpos
        mj.mj_kinematics(nm, nd)
        mj.mj_comPos(nm, nd)
        jac = self._jac
        mj.mj_jac(nm, nd, jac[:3], jac[3:], nd.xpos[self._hand_id], self._hand_id)
        jjt = jac @ jac.T
        jjt += np.eye(6) * (1e-12 * np.trace(jjt) / 6.0)
        return np.linalg.solve(jjt, jac @ tau)

    def tau_ext_hat_raw(self) -> np.ndarray:
        """The unfiltered estimate of the last period [N·m]."""
        return self._tau_ext_raw.copy()

    def contacts(self) -> int:
        """Number of active contacts."""
        return int(self.data.ncon)

    # -- viewer ---------------------------------------------------------------------------------
    @staticmethod
    def display_available() -> bool:
        if sys.platform == "darwin":
            return True
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))

    def launch_viewer(self) -> bool:
        """Open a passive MuJoCo viewer if a display exists; returns whether one is open. Never raises."""
        if self._viewer is not None:
            return True
        if not self.display_available():
            return False
        try:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        except Exception as exc:  # noqa: BLE001 - any viewer failure (no GL, no display) must not stop the sim
            _log.warning("MuJoCo viewer not available: %s", exc)
            self._viewer = None
        return self._viewer is not None

    def _maybe_sync_viewer(self) -> None:
        if self.data.time - self._viewer_last_sync < 1.0 / 60.0:
            return
        self._viewer_last_sync = self.data.time
        try:
            if self._viewer.is_running():
                self._viewer.sync()
            else:
                self._viewer = None
        except Exception as exc:  # noqa: BLE001  # pragma: no cover - viewer closed under us
            _log.warning("MuJoCo viewer lost: %s", exc)
            self._viewer = None

    def close_viewer(self) -> None:
        if self._viewer is not None:
            try:
                self._viewer.close()
            except Exception as exc:  # noqa: BLE001  # pragma: no cover
                _log.debug("closing the MuJoCo viewer failed: %s", exc)
            self._viewer = None
