"""``adbsmc tune``'s arguments and the :class:`~adbsmc_ros.studies.tune.TuneSpec` they build; the work is
:func:`adbsmc_ros.studies.tune.command`."""
from __future__ import annotations

from adbsmc_ros.studies import tune as job
from adbsmc_ros.studies.tune import BATCH, PLANTS, STARTUP, TEST_SEED0, TORQUE_WEIGHT, TuneSpec, controllers_named


def register(sub) -> None:
    p = sub.add_parser("tune", help="search a controller's gains on training seeds, judge them on held-out seeds",
                       description="Optuna TPE over the controller's gains (ranges from the parameter bounds), the "
                                   "objective a campaign on the training seeds; writes the best gains as a config "
                                   "file (tuned.yaml) and judges them against the initial gains on held-out seeds. "
                                   "Several controllers (comma-separated, or 'all'): the fair race. docs/tuning.md")
    p.add_argument("--controller", required=True, help="controller name, comma-separated names, or 'all'")
    p.add_argument("--plant", choices=PLANTS, default="twolink")
    p.add_argument("--config", default=None, help="base config (default: config/paper_2dof.yaml, panda.yaml, fr3.yaml)")
    p.add_argument("--scenarios", default=None, help="comma-separated (default: the campaign's per plant)")
    p.add_argument("--test-scenarios", dest="test_scenarios", default=None,
                   help="scenarios of the held-out judgement (default: --scenarios)")
    p.add_argument("--train-seeds", dest="train_seeds", type=int, default=3, help="training seeds 0..N-1 (default 3)")
    p.add_argument("--test-seeds", dest="test_seeds", type=int, default=10,
                   help=f"held-out seeds {TEST_SEED0}..{TEST_SEED0}+M-1 (default 10)")
    p.add_argument("--train-seed0", dest="train_seed0", type=int, default=0)
    p.add_argument("--test-seed0", dest="test_seed0", type=int, default=TEST_SEED0)
    p.add_argument("--trials", type=int, default=20, help="trials per controller, the initial gains included (default 20)")
    p.add_argument("--batch", type=int, default=BATCH, help=f"trials asked and run together (default {BATCH}; "
                                                             "the trials do not depend on --workers)")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    p.add_argument("--startup", type=int, default=STARTUP, help=f"random trials before TPE models (default {STARTUP})")
    p.add_argument("--duration", type=float, default=None, help="s per run (default panda 4, twolink 8)")
    p.add_argument("--settle-from", dest="settle_from", type=float, default=None,
                   help="start of the settled window, s (default panda 1, twolink 5)")
    p.add_argument("--torque-weight", dest="torque_weight", type=float, default=TORQUE_WEIGHT,
                   help=f"weight of the torque variation in the objective, rad per N·m (default {TORQUE_WEIGHT:g})")
    p.add_argument("--workers", type=int, default=2, help="local processes (default 2; 1 = in this process)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://host:port (default: local)")
    p.add_argument("--out", default="out/tune", help="folder: study.db (resumable), tuned.yaml, heldout.md, plots")
    p.add_argument("--no-progress", dest="no_progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    """The parsed arguments as a :class:`TuneSpec`, to the work."""
    return job.command(spec_of(args))


def spec_of(args) -> TuneSpec:
    """The :class:`TuneSpec` of the parsed arguments (checked by :func:`~adbsmc_ros.studies.tune.tune`)."""
    def split(s):
        return tuple(x.strip() for x in s.split(",") if x.strip()) if s else None

    return TuneSpec(plant=args.plant, controllers=tuple(controllers_named(split(args.controller), args.plant)),
                    config=args.config, scenarios=split(args.scenarios), test_scenarios=split(args.test_scenarios),
                    duration=args.duration, settle_from=args.settle_from, weight=args.torque_weight,
                    trials=args.trials, batch=args.batch, startup=args.startup, seed=args.seed,
                    train_seeds=args.train_seeds, test_seeds=args.test_seeds, train_seed0=args.train_seed0,
                    test_seed0=args.test_seed0, workers=args.workers, scheduler=args.scheduler, out=args.out,
                    progress=not args.no_progress)
