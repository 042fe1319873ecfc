"""``adbsmc paper``'s arguments; the work is :func:`adbsmc_ros.studies.paper.command`."""
from __future__ import annotations

from adbsmc_ros.studies import paper as job


def register(sub) -> None:
    p = sub.add_parser("paper", help="the paper's 2-DOF study: Table 2 and Figs. 3-8",
                       description="Run SMC, T2F-SFOSMC, AISMC and ADBSMC on the paper's 2-DOF Cases One and Two.")
    p.add_argument("--case", choices=("one", "two", "both"), default="both")
    p.add_argument("--duration", type=float, default=None, help="seconds per run (default: the config's, 20 s)")
    p.add_argument("--config", default=None, help="ROS 2 parameter file (default config/paper_2dof.yaml)")
    p.add_argument("--out", default="out/paper", help="output folder (default out/paper)")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default: one per core)")
    p.set_defaults(func=job.command)
