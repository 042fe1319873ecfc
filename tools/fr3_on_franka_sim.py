#!/usr/bin/env python3
"""Every controller on the FR3 (config/fr3.yaml) against franka-sim, through pylibfranka in-process.

    .venv/bin/python tools/fr3_on_franka_sim.py [--duration 4] [--controllers adbsmc,ctpd]

Starts franka-sim (adbsmc_ros.graph.franka_sim_peer: own network namespace, physics stepped once
per state, start at home), then per controller runs the FCI loop in one process — readOnce → the
controller (as the node runs it: law, SmoothStart at 900 N·m/s, τ_max) → writeOnce — for
``duration`` s of robot time on the smooth reference (no disturbance), and prints RMSE / max |e| of
joints 1–2 over t ≥ 1 s (after the ramp-in). Not a test: numbers for the README / docs.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile


def measure(name: str, duration: float) -> dict:
    import numpy as np
    import pylibfranka as pf

    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.smooth_start import SmoothStart

    setup = load_panda_setup("fr3")
    ctrl = setup.make_controller(name, setup.model)
    smooth = SmoothStart(7, setup.control_dt, 900.0, tau_max=setup.robot.tau_max)
    robot = pf.Robot("127.0.0.1", pf.RealtimeConfig.kIgnore)
    control = robot.start_torque_control()
    state, _ = control.readOnce()
    t0 = state.time.to_sec()
    ctrl.reset(0.0, np.array(state.q), np.array(state.dq))
    errs = []
    while True:
        t = state.time.to_sec() - t0
        if t > duration:
            break
        q, dq = np.array(state.q), np.array(state.dq)
        ref = setup.reference(t)
        tau_law, _ = ctrl.step(t, q, dq, ref)
        tau = smooth.filter(tau_law)[0]
        if ctrl.state.G_last is not None:
            ctrl.set_applied_torque(tau)
        if t >= 1.0:
            errs.append(q[:2] - ref.q_d[:2])
        control.writeOnce(pf.Torques(tau.tolist()))
        state, _ = control.readOnce()
    tq = pf.Torques([0.0] * 7)
    tq.motion_finished = True
    control.writeOnce(tq)
    e = np.array(errs)
    return {"controller": name, "rmse": float(np.sqrt(np.mean(e ** 2))), "max": float(np.abs(e).max()),
            "samples": len(e)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--controllers", default="smc,t2f_sfosmc,aismc,adbsmc,impedance,ctpd")
    ap.add_argument("--inside", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.inside:
        print(json.dumps(measure(a.inside, a.duration)), flush=True)
        return 0
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from adbsmc_ros.graph.franka_sim_peer import FrankaSimPeer

    rows = []
    for name in a.controllers.split(","):
        with FrankaSimPeer(os.path.join(tempfile.gettempdir(), f"fr3_franka_sim_{name}.log")) as peer:
            out = subprocess.run([*peer.netns_prefix, sys.executable, os.path.abspath(__file__), "--inside", name,
                                  "--duration", str(a.duration)], capture_output=True, text=True, timeout=600)
            if out.returncode != 0:
                print(out.stderr[-2000:], file=sys.stderr)
                return 1
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"{name:12s} RMSE {rows[-1]['rmse']:.2e} rad  max|e| {rows[-1]['max']:.2e} rad", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
