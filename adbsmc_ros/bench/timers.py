"""What ``adbsmc bench`` times in this process: the controllers' steps beside the Pinocchio floor, the
controller node's cycle without the middleware, one offline run (set-up and loop). docs/speed.md.
"""
from __future__ import annotations

import gc
import time
from collections.abc import Callable, Sequence

import numpy as np

from adbsmc_ros.bench.targets import CONTROLLER_NAMES


# -- in-process measurements ---------------------------------------------------------------------------

def time_controller_steps(n_steps: int = 20000, names: Sequence[str] = CONTROLLER_NAMES, blocks: int = 20,
                          progress: Callable[[str], None] | None = None) -> dict:
    """Wall time [s] of each ``controller.step`` on the Panda (config/panda.yaml, commands without G)
    and of the floor (crba + nle + gravity), ``n_steps`` each, in ``blocks`` interleaved blocks.

    States: q = q_d + 2 mrad·sin(…), q̇ = q̇_d + 0.05 rad/s·cos(…) along the reference (deterministic);
    after each step the command is reported as applied (``set_applied_torque``, outside the timing),
    as the node does. Returns {"floor": samples, name: samples}.
    """
    import pinocchio as pin

    from adbsmc_ros.core.models import PinocchioModel
    from adbsmc_ros.core.config import load_panda_setup

    setup = load_panda_setup()
    model = PinocchioModel()
    n = model.n
    per_block = max(1, n_steps // blocks)
    total = per_block * blocks
    dt = setup.control_dt
    idx = np.arange(n)
    refs, qs, dqs = [], [], []
    for k in range(total):
        t = k * dt
        r = setup.reference(t)
        refs.append(r)
        qs.append(r.q_d + 2e-3 * np.sin(3.0 * t + idx))
        dqs.append(r.dq_d + 0.05 * np.cos(2.0 * t + 2.0 * idx))
    ctrls = {name: setup.make_controller(name, model) for name in names}
    for c in ctrls.values():
        c.reset(0.0, qs[0], dqs[0])
    out = {"floor": np.empty(total), **{name: np.empty(total) for name in names}}
    pm, pd = model.model, model.data
    crba, nle, grav = pin.crba, pin.nonLinearEffects, pin.computeGeneralizedGravity
    pc = time.perf_counter
    gc.collect()
    gc.freeze()
    for b in range(blocks):
        lo = b * per_block
        fl = out["floor"]
        for k in range(lo, lo + per_block):
            q, dq = qs[k], dqs[k]
            t0 = pc()
            crba(pm, pd, q)
            nle(pm, pd, q, dq)
            grav(pm, pd, q)
            fl[k] = pc() - t0
        for name, c in ctrls.items():
            step, apply, samples = c.step, c.set_applied_torque, out[name]
            for k in range(lo, lo + per_block):
                t, q, dq, r = k * dt, qs[k], dqs[k], refs[k]
                t0 = pc()
                tau, _ = step(t, q, dq, r)
                samples[k] = pc() - t0
                apply(tau)
        if progress is not None:
            progress(f"controller steps: block {b + 1}/{blocks}")
    gc.unfreeze()
    return out


def time_node_cycle(n_steps: int = 10000, name: str = "adbsmc", source: str = "array") -> np.ndarray:
    """Wall time [s] of the controller node's cycle without the middleware:
    :meth:`~adbsmc_ros.core.control_loop.ControlLoop.answer` (name mapping of a JointState-like
    state, checks, reference, law + observer, smooth start, applied torque, internals) on the Panda,
    ``n_steps`` consecutive states along the reference. ``source``: ``"array"`` (array.array fields, as
    an rclpy message) or ``"cdr"`` (what the node reads: the views of ``JointStateReader`` on received
    CDR bytes, float64 at offset 4 mod 8; the read itself is not timed)."""
    import array

    from adbsmc_ros.core.models import PinocchioModel
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.control_loop import ControlLoop

    if source not in ("array", "cdr"):
        raise ValueError(f"time_node_cycle: unknown source {source!r} (array, cdr)")
    setup = load_panda_setup()
    ctrl = setup.make_controller(name, PinocchioModel())
    loop = ControlLoop(ctrl, setup.reference, list(setup.joint_names), setup.control_dt, 900.0, 0.0)
    dt_ns = int(round(setup.control_dt * 1e9))
    idx = np.arange(ctrl.n)
    states = []
    if source == "cdr":
        from adbsmc_ros.ros.cdr import JointStateCodec, JointStateReader

        codec, reader = JointStateCodec(setup.joint_names), JointStateReader(setup.joint_names)
    for k in range(n_steps):
        r = setup.reference(k * setup.control_dt)
        q = r.q_d + 2e-3 * np.sin(3e-3 * k + idx)
        if source == "cdr":
            codec.position[:], codec.velocity[:] = q, r.dq_d
            codec.set_stamp(k * dt_ns)
            v = reader.read(codec.to_bytes())  # a view on bytes, as the node's raw subscription gets
            states.append((v.name, k * dt_ns, v.position, v.velocity))
        else:
            states.append((list(setup.joint_names), k * dt_ns, array.array("d", q), array.array("d", r.dq_d)))
    out = np.empty(n_steps)
    pc = time.perf_counter
    answer = loop.answer
    gc.collect()
    gc.freeze()
    for k, (names, t_ns, pos, vel) in enumerate(states):
        t0 = pc()
        answer(names, t_ns, pos, vel)
        out[k] = pc() - t0
    gc.unfreeze()
    return out


def offline_rtf(which: str, duration: float | None = None) -> dict:
    """One offline run of ADBSMC — ``panda`` (the impact scenario, 8 s) or ``twolink`` (the paper's Case
    One, 20 s) — timed in two parts: ``setup_s`` (config, model, plant, controller: everything before
    the first step) and ``loop_s`` (the stepping loop); ``rtf`` = simulated s per wall s of the loop."""
    t0 = time.perf_counter()
    if which == "panda":
        from adbsmc_ros.offline.panda import run_offline

        T = 8.0 if duration is None else float(duration)
        info = run_offline("adbsmc", "impact", duration=T).info
        setup_s = info["setup_s"]
    elif which == "twolink":
        from adbsmc_ros.offline.two_dof import load_paper_config, run_case

        T = 20.0 if duration is None else float(duration)
        exp, gains = load_paper_config()
        t1 = time.perf_counter()
        info = run_case("adbsmc", "case_one", exp, gains, duration=T).info
        setup_s = (t1 - t0) + info["setup_s"]  # the paper's config file is part of the set-up
    else:
        raise ValueError(f"offline_rtf: unknown runner {which!r} (panda, twolink)")
    wall = time.perf_counter() - t0
    return {"sim_s": T, "wall_s": wall, "setup_s": setup_s, "loop_s": info["loop_s"], "rtf": T / info["loop_s"]}
