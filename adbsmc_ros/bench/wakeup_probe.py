"""A 1 kHz SCHED_FIFO sleeper that records how late it wakes: the machine's own wake-up latency, for
``adbsmc bench`` where Debian's ``cyclictest`` (rt-tests) is not installed (docs/speed.md).

::

    python -m adbsmc_ros.bench.wakeup_probe [--priority 90] [--interval-us 1000] [--seconds S]

Sets SCHED_FIFO at ``--priority`` where permitted (else stays SCHED_OTHER and says so), sleeps to
absolute deadlines every ``--interval-us`` (``time.sleep``: clock_nanosleep on CLOCK_MONOTONIC),
keeps each wake-up's lateness in memory and, at SIGINT/SIGTERM or after ``--seconds``, prints
``# policy NAME PRIORITY`` and one ``0:count:latency_us`` line per wake-up — cyclictest's ``-v``
format, read by :func:`adbsmc_ros.bench.accounting.parse_latencies`. A deadline missed by more
than a period is skipped (as cyclictest does), so one stall is one late wake-up. Python adds its
own few µs to every figure; a stall of the machine (≥ 20 ms) shows the same.
"""
from __future__ import annotations

import argparse
import array
import os
import signal
import sys
import time

__all__ = ["main"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="wakeup_probe", description=__doc__.split("\n\n")[0])
    ap.add_argument("--priority", type=int, default=90)
    ap.add_argument("--interval-us", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: at SIGINT/SIGTERM)")
    args = ap.parse_args(argv)
    policy, prio = "SCHED_OTHER", 0
    if args.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
            policy, prio = "SCHED_FIFO", args.priority
        except (OSError, AttributeError) as exc:
            print(f"# SCHED_FIFO {args.priority} not permitted ({exc}): SCHED_OTHER", flush=True)
    stop = [False]

    def _stop(*_):
        stop[0] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    period = int(args.interval_us) * 1000
    lat = array.array("q")
    now_ns, sleep = time.perf_counter_ns, time.sleep
    t_end = now_ns() + int(args.seconds * 1e9) if args.seconds > 0 else None
    nxt = now_ns() + period
    while not stop[0]:
        left = nxt - now_ns()
        if left > 0:
            sleep(left * 1e-9)
        t = now_ns()
        lat.append(t - nxt)
        nxt += period
        if t > nxt:  # missed whole periods: start again from now (one stall, one late wake-up)
            nxt += ((t - nxt) // period + 1) * period
        if t_end is not None and t >= t_end:
            break
    out = [f"# policy {policy} {prio}"]
    out += [f"0:{i}:{max(0, v) // 1000}" for i, v in enumerate(lat)]
    sys.stdout.write("\n".join(out) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
