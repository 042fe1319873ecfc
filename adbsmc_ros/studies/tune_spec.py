"""What ``adbsmc tune`` is asked to do: :class:`TuneSpec` (what to tune, the budget, the seeds, where to
run), built by the command's arguments (:mod:`adbsmc_ros.commands.tune`) or by a caller, checked by
:func:`adbsmc_ros.studies.tune.tune`; the defaults of the budget and the seeds. docs/tuning.md.
"""
from __future__ import annotations

from dataclasses import dataclass

from adbsmc_ros.studies import campaign

__all__ = ["TuneSpec", "controllers_named", "TORQUE_WEIGHT", "BATCH", "STARTUP", "TEST_SEED0"]

TORQUE_WEIGHT = 1e-3        # rad per (N·m per step): 1 N·m/step of torque variation weighs as 1 mrad RMSE
BATCH = 4                   # trials asked (and run in parallel) together; fixed, independent of --workers
STARTUP = 8                 # TPE's random start: trials (the initial gains included) before it models anything
TEST_SEED0 = 1000           # first held-out seed (training seeds start at 0)


@dataclass(frozen=True)
class TuneSpec:
    """What ``adbsmc tune`` does: built by the command's arguments (:mod:`adbsmc_ros.commands.tune`) or by a
    caller; checked by :func:`tune`. ``None`` for scenarios, duration and settle_from: the campaign's per plant;
    ``test_scenarios`` None: the training scenarios."""

    # what to tune, and on what
    plant: str = "twolink"
    controllers: tuple[str, ...] = ("adbsmc",)
    config: str | None = None
    scenarios: tuple[str, ...] | None = None
    test_scenarios: tuple[str, ...] | None = None
    duration: float | None = None
    settle_from: float | None = None
    weight: float = TORQUE_WEIGHT
    # the budget: trials per controller, asked in batches, TPE's random start, the sampler's seed
    trials: int = 20
    batch: int = BATCH
    startup: int = STARTUP
    seed: int = 0
    # the seeds: training seeds train_seed0.., held-out seeds test_seed0..
    train_seeds: int = 3
    test_seeds: int = 10
    train_seed0: int = 0
    test_seed0: int = TEST_SEED0
    # where to run, and where to write
    workers: int = 2
    scheduler: object = None
    out: str = "out/tune"
    progress: bool = True


def controllers_named(names, plant: str) -> list[str]:
    """``--controller``'s names: ``['all']`` is the campaign's controllers of the plant (+ CT-PD on the 2-DOF)."""
    names = list(names or [])
    if names == ["all"]:
        names = list(campaign.DEFAULTS["twolink" if plant == "twolink" else "panda"]["controllers"])
        if plant == "twolink":
            names.append("ctpd")
    return names
