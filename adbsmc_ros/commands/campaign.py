"""``adbsmc campaign``'s arguments; the work is :func:`adbsmc_ros.studies.campaign.command`."""
from __future__ import annotations

from adbsmc_ros.studies import campaign as job
from adbsmc_ros.studies.campaign import PLANTS


def register(sub) -> None:
    p = sub.add_parser("campaign", help="Monte Carlo over seeds x model uncertainty, with confidence intervals",
                       description="Run controllers × scenarios × seeds (each seed its own plant error) on the "
                                   "offline runners; means, 95 % intervals, paired comparisons, tables and box plots.")
    p.add_argument("--plant", choices=PLANTS, default="panda")
    p.add_argument("--controllers", default=None, help="comma-separated (default: per plant)")
    p.add_argument("--scenarios", default=None, help="comma-separated (default: panda random,joint_step,impact; "
                                                      "twolink case_one,case_two)")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--seed0", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--duration", type=float, default=None, help="s per run (default panda 4, twolink 8)")
    p.add_argument("--workers", type=int, default=2, help="local processes (default 2; 1 = in this process)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://host:port (default: local)")
    p.add_argument("--reference", default=None, help="controller the others are compared with (default: the first)")
    p.add_argument("--json", default=None, help="write the summary list (+ paired comparisons) as JSON")
    p.add_argument("--out", default=None, help="folder for table.md, runs.json, campaign.json and plots")
    p.add_argument("--no-progress", dest="no_progress", action="store_true", help="no progress bar")
    p.add_argument("--from-runs", dest="from_runs", default=None,
                   help="recompute statistics, tables and plots from a previous runs.json instead of running")
    p.add_argument("--rerun", default=None, metavar="CONTROLLER,SCENARIO,SEED",
                   help="run one job of the campaign again and write its report page into --out (campaign.html names it)")
    p.set_defaults(func=job.command)
