"""``adbsmc observer-gain``'s arguments; the work is :func:`adbsmc_ros.studies.observer_gain.command`."""
from __future__ import annotations

from adbsmc_ros.core.observer_gain import ROBOTS
from adbsmc_ros.studies import observer_gain as job


def register(sub) -> None:
    p = sub.add_parser("observer-gain", help="the observer gain from the LMI of Eq. 18 (cvxpy)",
                       description="Solve the paper's Eq. 18 for X_inv = rho~^-1 with a bound on ||dM/dt|| and the "
                                   "1 kHz bandwidth cap; compare with Table 1 (2-DOF) / the bandwidth rule (Panda).")
    p.add_argument("--robot", choices=ROBOTS, default="panda")
    p.add_argument("--json", default=None, help="write the result as JSON")
    p.add_argument("--psi-mode", dest="psi_mode", choices=("scalar", "mass"), default=None,
                   help="scalar: the paper's psi I; mass: mu M(q) (default: per robot)")
    p.add_argument("--region", type=float, default=None, help="operating region home ± R rad (default: per robot)")
    p.add_argument("--box", action="store_true", help="use the whole joint box (no region)")
    p.add_argument("--bandwidth-dt", dest="bandwidth_dt", type=float, default=None,
                   help="cap: max eig(X_inv M^-1) * control_dt (default 0.3)")
    p.add_argument("--margin", type=float, default=None, help="safety margin on psi (default 0.25)")
    p.add_argument("--psi", dest="psi_override", type=float, default=None, help="use this psi instead of the bound")
    p.add_argument("--poses", type=int, default=None, help="random poses in the grid (default 60)")
    p.add_argument("--closed-loop", dest="closed_loop", action="store_true",
                   help="run ADBSMC with both gains on the offline runners")
    p.add_argument("--duration", type=float, default=None, help="closed-loop run length [s] (default: the config's)")
    p.set_defaults(func=job.command)
