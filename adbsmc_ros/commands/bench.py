"""``adbsmc bench``'s arguments; the work is :func:`adbsmc_ros.bench.record.command`."""
from __future__ import annotations

import argparse
import os

from adbsmc_ros.bench import measures
from adbsmc_ros.bench import record as job


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="measure the machine's floor and ours (table + JSON)",
                              description=job.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=60.0,
                   help="length of the realtime full-graph run [s] (default 60)")
    p.add_argument("--json", default=None, help="write the record here (default: OUT/bench.json)")
    p.add_argument("--out", default=os.path.join("out", "bench"), help="working folder (default: out/bench)")
    p.add_argument("--steps", type=int, default=20000, help="controller steps per controller (default 20000)")
    p.add_argument("--echo-seconds", type=float, default=10.0, help="length of the echo floor [s] (default 10)")
    p.add_argument("--what", default="default",
                   help="stages to run, comma-separated (stage names or groups; default: all but profile)")
    p.add_argument("--fci-seconds", type=float, default=measures.FCI_PEER_SECONDS,
                   help="robot time of the fci_peer stage [s] (default 30)")
    p.add_argument("--profile-seconds", type=float, default=4.0,
                   help="sim time of the profile stage [s] (default 4; py-spy slows the graph several fold)")
    p.set_defaults(func=job.command)
