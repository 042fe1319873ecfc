"""``adbsmc bench``'s ``make_run`` stage: ``make run`` as a user runs it, timed from start to exit. docs/speed.md.
"""
from __future__ import annotations

import json
import os
import time




# -- `make run` as a user runs it ---------------------------------------------------------------------

def make_run(workdir: str, log=None) -> dict:
    """What ``make run`` runs — ``adbsmc run`` (ADBSMC, impact, 8 s, lockstep, plots) in a fresh
    process — timed from start to exit: ``wall_s``, and ``after_last_step_s`` (from the bridge's last
    step to the exit: the recorder's drain, the bag read, metrics and plots)."""
    import subprocess
    import sys

    out = os.path.join(os.path.abspath(workdir), "run")
    exe = os.path.join(os.path.dirname(sys.executable), "adbsmc")
    argv = [exe] if os.path.exists(exe) else [sys.executable, "-c", "import sys; from adbsmc_ros.cli import main; "
                                                                    "sys.exit(main())"]
    argv += ["run", "--out", out]
    os.makedirs(workdir, exist_ok=True)
    t0 = time.perf_counter_ns()
    with open(os.path.join(workdir, "make_run.log"), "w", encoding="utf-8") as fh:
        rc = subprocess.run(argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL).returncode
    t1 = time.perf_counter_ns()
    after = sps = None
    try:
        with open(os.path.join(out, "bridge.json"), encoding="utf-8") as fh:
            s = json.load(fh)
        if s.get("t_end_ns"):
            after = (t1 - s["t_end_ns"]) * 1e-9
        sps = s.get("steps_per_second")
    except (OSError, ValueError):
        pass
    if rc != 0:
        raise RuntimeError(f"adbsmc run exited with {rc} (log {os.path.join(workdir, 'make_run.log')})")
    return {"wall_s": (t1 - t0) * 1e-9, "after_last_step_s": after, "steps_per_second": sps, "returncode": rc}
