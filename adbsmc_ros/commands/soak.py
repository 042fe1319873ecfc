"""``adbsmc soak``'s arguments; the work is :func:`adbsmc_ros.bench.soak.command`."""
from __future__ import annotations

import argparse

from adbsmc_ros.bench import soak as job


def register(subparsers) -> None:
    p = subparsers.add_parser("soak", help="long realtime and lockstep runs: memory, violations, bag, CPU per step",
                              description=job.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--realtime-minutes", type=float, default=10.0)
    p.add_argument("--lockstep-minutes", type=float, default=30.0)
    p.add_argument("--minutes", type=float, default=None, help="both phases this long (a short soak: make soak SOAK_MINUTES=2)")
    p.add_argument("--controller", default="adbsmc")
    p.add_argument("--scenario", default="random", help="random (a disturbance all the time), joint_step, impact, w_q")
    p.add_argument("--sample-period", type=float, default=10.0, help="s between RSS / CPU samples")
    p.add_argument("--no-rt", action="store_true", help="no SCHED_FIFO in the realtime phase")
    p.add_argument("--out", default="out/soak")
    p.set_defaults(func=job.command)
