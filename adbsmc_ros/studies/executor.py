"""The one executor of the studies' runs (campaign, tune, paper, compare): a job function over a list of jobs, in this
process (1 worker), in a spawn pool of processes kept open until :meth:`Executor.close`, or on a Dask
scheduler (an address, or a ``distributed.Client`` handed in); results come back in the order of the
jobs whatever order they ran in, so the same jobs give the same rows on 1, 2 or a cluster of workers.
docs/tuning.md.
"""
from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

__all__ = ["Executor", "TimedRun", "timed", "progress_bar"]


@dataclass(frozen=True)
class TimedRun:
    """A job's result and the wall time it took in its worker, s."""

    result: object
    wall_s: float


def timed(fn: Callable, *args, **kwargs) -> TimedRun:
    """``fn(*args, **kwargs)`` and its wall time."""
    t0 = time.perf_counter()
    result = fn(*args, **kwargs)
    return TimedRun(result=result, wall_s=time.perf_counter() - t0)


def progress_bar(total: int, enabled: bool = True):
    """A tqdm bar counting runs (disabled: counts silently)."""
    from tqdm import tqdm

    return tqdm(total=total, disable=not enabled, unit="run", dynamic_ncols=True)


class Executor:
    """Runs ``fn`` over jobs: ``workers == 1`` in this process, else a spawn pool of ``workers`` processes
    (``ProcessPoolExecutor``: fewer than 1 is its error); ``scheduler`` (an address or a Client) uses Dask
    instead. A Client it opened itself, and the pool, close with :meth:`close` (or the ``with`` block)."""

    def __init__(self, fn: Callable, workers: int = 2, scheduler=None):
        self.fn, self.workers, self.scheduler = fn, int(workers), scheduler
        self._pool = self._client = None
        self._own_client = False
        if scheduler is not None:
            from distributed import Client

            self._own_client = not hasattr(scheduler, "submit")
            self._client = Client(scheduler) if self._own_client else scheduler
        elif self.workers != 1:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"))

    def map(self, jobs: Sequence, bar=None, order: Sequence[int] | None = None,
            on_result: Callable[[int, object], None] | None = None) -> list:
        """``fn(job)`` for every job, started in ``order`` (indices; default: the jobs' own), returned in
        the order of ``jobs``; as each result arrives ``bar`` (a progress bar) counts it and
        ``on_result(index, result)`` sees it (a progress line)."""
        jobs = list(jobs)
        order = list(range(len(jobs))) if order is None else list(order)
        out: list = [None] * len(jobs)
        if self._client is not None:
            from distributed import as_completed as dask_completed

            futs = self._client.map(self.fn, [jobs[i] for i in order], pure=False)
            index = {f.key: i for i, f in zip(order, futs, strict=True)}
            for fut in dask_completed(futs):
                i = index[fut.key]
                out[i] = fut.result()
                self._arrived(bar, on_result, i, out[i])
        elif self._pool is not None:
            pending = {self._pool.submit(self.fn, jobs[i]): i for i in order}
            for fut in as_completed(pending):
                i = pending[fut]
                out[i] = fut.result()
                self._arrived(bar, on_result, i, out[i])
        else:
            for i in order:
                out[i] = self.fn(jobs[i])
                self._arrived(bar, on_result, i, out[i])
        return out

    @staticmethod
    def _arrived(bar, on_result, i: int, result) -> None:
        if bar is not None:
            bar.update(1)
        if on_result is not None:
            on_result(i, result)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
        if self._client is not None and self._own_client:
            self._client.close()

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
