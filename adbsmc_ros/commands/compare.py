"""``adbsmc compare``'s arguments; the work is :func:`adbsmc_ros.studies.compare.command`."""
from __future__ import annotations

from adbsmc_ros.core.controllers import CONTROLLERS
from adbsmc_ros.core.scenarios import SCENARIOS
from adbsmc_ros.studies import compare as job
from adbsmc_ros.studies.compare import RUNNERS


def register(sub) -> None:
    p = sub.add_parser("compare", help="every controller on one Panda scenario: Table 3 and Figs. 10-13",
                       description="Run every controller on a Panda scenario (MuJoCo plant behind FCI semantics); "
                                   "write metrics.json, table.md (Table 3 layout, joints 1-2) and figures.")
    p.add_argument("--scenario", required=True, choices=SCENARIOS)
    p.add_argument("--duration", type=float, default=None, help="seconds per run (default: the scenario's, 8 s)")
    p.add_argument("--out", default=None, help="output folder (default out/compare/<scenario>)")
    p.add_argument("--controllers", default=None,
                   help=f"comma-separated subset (default: config/panda.yaml's list; known: {','.join(CONTROLLERS)})")
    p.add_argument("--runner", choices=RUNNERS, default="offline",
                   help="offline (one process, no ROS; default) or graph (the lockstep ROS 2 graph)")
    p.add_argument("--offline", action="store_true", help="same as --runner offline")
    p.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    p.add_argument("--config", default=None, help="ROS 2 parameter file (default config/panda.yaml)")
    p.set_defaults(func=job.command)
