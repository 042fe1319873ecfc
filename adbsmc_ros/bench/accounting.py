"""Where the CPU goes: per-process CPU and wake-ups over a known window, the machine's wake-up latency,
and py-spy profiles reduced to per-step costs — what ``adbsmc bench`` accounts with (docs/speed.md).

* :class:`ProcSampler` reads, in a thread of the bench, ``utime + stime`` of each registered process
  (``/proc/<pid>/stat``: all its threads) and, less often, each thread's CPU and voluntary context
  switches (``/proc/<pid>/task/<tid>/{stat,status}``) with ``time.perf_counter_ns`` stamps — the
  clock (CLOCK_MONOTONIC) the bridges and the echo stamp their windows with, so a window a node
  reports is cut out of the samples by linear interpolation (:func:`window_delta`);
* :class:`WakeupProbe` runs a SCHED_FIFO 1 kHz sleeper — Debian's ``cyclictest`` (rt-tests), or
  :mod:`adbsmc_ros.bench.wakeup_probe` where it is missing — and reduces its latencies to
  p50/p99/max and the stalls of ≥ 20 ms (:func:`wakeup_stats`);
* :func:`pyspy_top` reduces py-spy's raw (collapsed) stacks to the top items of a node's cycle.

The reductions are pure functions of plain data (unit-tested in test/unit/commands/test_bench.py); no timing is asserted.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence

__all__ = ["CLK_TCK", "ProcSampler", "read_proc_cpu", "read_threads", "value_at", "window_delta",
           "per_step", "threads_per_step", "WakeupProbe", "parse_latencies", "wakeup_stats", "count_stalls",
           "STALL_US", "pyspy_top", "rt_time_limit", "scheduling_of"]

#: clock ticks per second of /proc's utime and stime (USER_HZ, 100 on Linux)
CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
#: µs: a wake-up this late is a stall of the machine (FCI allows 20 lost 1 ms cycles)
STALL_US = 20_000


# -- /proc readers -------------------------------------------------------------------------------

def _stat_fields(text: str) -> list[str]:
    """Fields of a /proc stat line after the command name (which may hold spaces and parentheses)."""
    return text[text.rindex(")") + 2:].split()


def read_proc_cpu(pid: int) -> int | None:
    """utime + stime [clock ticks] of the whole process (every thread), or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            f = _stat_fields(fh.read())
    except (OSError, ValueError):
        return None
    return int(f[11]) + int(f[12])  # fields 14 and 15 of proc(5), counted from 1 with pid and comm


def read_threads(pid: int) -> dict[int, tuple[str, int, int]] | None:
    """{tid: (thread name, utime + stime [ticks], voluntary context switches)} of a process, or None;
    the main thread (tid = pid: rclpy's executor and every callback of our nodes) is named ``main``."""
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return None
    for tid in tids:
        base = f"/proc/{pid}/task/{tid}"
        try:
            with open(f"{base}/stat", encoding="ascii", errors="replace") as fh:
                text = fh.read()
            with open(f"{base}/status", encoding="ascii", errors="replace") as fh:
                status = fh.read()
        except OSError:
            continue  # the thread ended meanwhile
        name = "main" if int(tid) == int(pid) else text[text.index("(") + 1:text.rindex(")")]
        f = _stat_fields(text)
        m = re.search(r"^voluntary_ctxt_switches:\s*(\d+)", status, re.M)
        out[int(tid)] = (name, int(f[11]) + int(f[12]), int(m.group(1)) if m else 0)
    return out


class ProcSampler:
    """CPU of registered processes every ``period`` s, their threads every ``thread_every``-th sample.

    ``samples[name]`` is a list of ``(t_ns, ticks)``; ``thread_samples[name]`` a list of ``(t_ns,
    read_threads(pid))``. A process that is gone is no longer sampled (its last sample stays)."""

    def __init__(self, period: float = 0.02, thread_every: int = 5):
        self.period = float(period)
        self.thread_every = max(1, int(thread_every))
        self.pids: dict[str, int] = {}
        self.samples: dict[str, list[tuple[int, int]]] = {}
        self.thread_samples: dict[str, list[tuple[int, dict]]] = {}
        self._gone: set[str] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add(self, name: str, pid: int) -> None:
        with self._lock:
            if self.pids.get(name) != pid:
                self.pids[name] = int(pid)
                self.samples[name] = []
                self.thread_samples[name] = []
                self._gone.discard(name)

    def sample(self, threads: bool = False) -> None:
        with self._lock:
            pids = {n: p for n, p in self.pids.items() if n not in self._gone}
        for name, pid in pids.items():
            t = time.perf_counter_ns()
            cpu = read_proc_cpu(pid)
            if cpu is None:
                self._gone.add(name)
                continue
            self.samples[name].append((t, cpu))
            if threads:
                th = read_threads(pid)
                if th:
                    self.thread_samples[name].append((time.perf_counter_ns(), th))

    def _run(self) -> None:
        k = 0
        while not self._stop.is_set():
            self.sample(threads=k % self.thread_every == 0)
            k += 1
            self._stop.wait(self.period)

    def start(self) -> ProcSampler:
        self._thread = threading.Thread(target=self._run, name="proc_sampler", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)

    def __enter__(self) -> ProcSampler:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


# -- pure reductions -------------------------------------------------------------------------------

def value_at(series: Sequence[tuple[int, float]], t: int, slack: int = 0) -> float | None:
    """Linear interpolation of a non-decreasing counter ``[(t, v), ...]`` at ``t``; outside the sampled
    span it is the first / last value if ``t`` is within ``slack`` of it, else None."""
    if not series:
        return None
    if t <= series[0][0]:
        return float(series[0][1]) if series[0][0] - t <= slack else None
    if t >= series[-1][0]:
        return float(series[-1][1]) if t - series[-1][0] <= slack else None
    lo, hi = 0, len(series) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if series[mid][0] <= t:
            lo = mid
        else:
            hi = mid
    (t0, v0), (t1, v1) = series[lo], series[hi]
    return v0 + (v1 - v0) * (t - t0) / (t1 - t0) if t1 > t0 else float(v1)


def window_delta(series, t0: int, t1: int, slack: int = 0) -> float | None:
    """Increase of a counter over ``[t0, t1]`` (None when the samples do not cover the window)."""
    a, b = value_at(series, t0, slack), value_at(series, t1, slack)
    return None if a is None or b is None else b - a


def per_step(samples: Mapping[str, Sequence], t0: int, t1: int, steps: int, slack: int = 0,
             tick_s: float = 1.0 / CLK_TCK) -> dict:
    """{name: CPU µs per step over [t0, t1], ..., "total": their sum} from :attr:`ProcSampler.samples`
    (``tick_s``: seconds per counter unit); a name whose samples miss the window is None (and so is
    the total)."""
    out: dict = {}
    if steps <= 0:
        return {**{n: None for n in samples}, "total": None}
    for name, series in samples.items():
        d = window_delta(series, t0, t1, slack)
        out[name] = None if d is None else d * tick_s * 1e6 / steps
    vals = list(out.values())
    out["total"] = None if not vals or any(v is None for v in vals) else sum(vals)
    return out


def threads_per_step(thread_samples: Sequence[tuple[int, Mapping]], t0: int, t1: int, steps: int,
                     slack: int = 0, tick_s: float = 1.0 / CLK_TCK) -> dict:
    """Per thread name (threads of one name summed, e.g. a pool): ``{name: {"cpu_us": per step,
    "wakeups": voluntary context switches per step, "threads": how many}}`` over [t0, t1], plus
    ``"_all"`` (every thread). A thread absent from a sample counts from 0 (started later)."""
    if steps <= 0 or not thread_samples:
        return {}
    tids: dict[int, str] = {}
    for _, th in thread_samples:
        for tid, (name, _cpu, _vol) in th.items():
            tids.setdefault(tid, name)
    out: dict[str, dict] = {}
    for tid, name in tids.items():
        cpu = [(t, th[tid][1] if tid in th else 0) for t, th in thread_samples]
        vol = [(t, th[tid][2] if tid in th else 0) for t, th in thread_samples]
        # a thread that ended keeps its last value (counters do not fall)
        for series in (cpu, vol):
            for i in range(1, len(series)):
                if series[i][1] < series[i - 1][1]:
                    series[i] = (series[i][0], series[i - 1][1])
        dc, dv = window_delta(cpu, t0, t1, slack), window_delta(vol, t0, t1, slack)
        if dc is None or dv is None:
            continue
        o = out.setdefault(name, {"cpu_us": 0.0, "wakeups": 0.0, "threads": 0})
        o["cpu_us"] += dc * tick_s * 1e6 / steps
        o["wakeups"] += dv / steps
        o["threads"] += 1
    if out:
        out["_all"] = {"cpu_us": sum(v["cpu_us"] for v in out.values()),
                       "wakeups": sum(v["wakeups"] for v in out.values()),
                       "threads": sum(v["threads"] for v in out.values())}
    return out


# -- the machine's wake-up latency ---------------------------------------------------------------

_LAT_RX = re.compile(r"^\s*(\d+):\s*(\d+):\s*(\d+)\s*$", re.M)


def parse_latencies(text: str) -> list[int]:
    """Latencies [µs] in order from ``cyclictest -v`` output (``thread:count:latency`` lines; the
    probe of :mod:`~adbsmc_ros.bench.wakeup_probe` writes the same); other lines are ignored."""
    return [int(m.group(3)) for m in _LAT_RX.finditer(text)]


def count_stalls(latencies_us: Sequence[float], threshold_us: float = STALL_US) -> int:
    """Stalls: runs of consecutive wake-ups at least ``threshold_us`` late (one stall of the machine
    makes one late wake-up, or a run of them when the sleeper catches up period by period)."""
    n, inside = 0, False
    for v in latencies_us:
        late = v >= threshold_us
        if late and not inside:
            n += 1
        inside = late
    return n


def wakeup_stats(latencies_us: Sequence[float], threshold_us: float = STALL_US) -> dict:
    """{count, p50, p99, max [µs], stalls_over_20ms} of a wake-up probe's latencies."""
    import numpy as np

    a = np.asarray(latencies_us, dtype=float)
    if a.size == 0:
        return {"count": 0, "p50": None, "p99": None, "max": None, "stalls_over_20ms": None}
    p50, p99 = np.percentile(a, [50.0, 99.0])
    return {"count": int(a.size), "p50": float(p50), "p99": float(p99), "max": float(a.max()),
            "stalls_over_20ms": count_stalls(a, threshold_us)}


class WakeupProbe:
    """A SCHED_FIFO sleeper waking every ``interval_us``: ``cyclictest`` when installed (rt-tests,
    ``make bench`` installs it as root), else our own probe; :meth:`stop` ends it, :meth:`result`
    gives :func:`wakeup_stats` plus which tool ran at which policy.

    ``priority`` 90 is above the graph's nodes (bridge 80, controller 70): what it sees late is the
    machine (the kernel, the hypervisor, RT throttling), not our nodes. Runs as a child of this
    process, so it inherits :func:`rt_time_limit`."""

    def __init__(self, out_path: str, priority: int = 90, interval_us: int = 1000, tool: str = "auto"):
        self.out_path = os.fspath(out_path)
        self.priority = int(priority)
        self.interval_us = int(interval_us)
        self.tool = tool
        self.popen: subprocess.Popen | None = None
        self.used: str | None = None
        self.note: str | None = None
        self._fh = None

    def _argv(self, tool: str) -> list[str]:
        if tool == "cyclictest":
            return [shutil.which("cyclictest") or "cyclictest", "-m", "-q", "-v", "--default-system", "-t", "1",
                    "-p", str(self.priority), "-i", str(self.interval_us)]
        return [sys.executable, "-m", "adbsmc_ros.bench.wakeup_probe", "--priority", str(self.priority),
                "--interval-us", str(self.interval_us)]

    def start(self) -> WakeupProbe:
        tools = ["cyclictest", "python"] if self.tool == "auto" else [self.tool]
        if "cyclictest" in tools and shutil.which("cyclictest") is None:
            tools.remove("cyclictest")
            self.note = "cyclictest not installed (Debian rt-tests; make bench installs it as root)"
        for tool in tools:
            self._fh = open(self.out_path, "w", encoding="utf-8")
            self.popen = subprocess.Popen(self._argv(tool), stdout=self._fh, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL, start_new_session=True)
            time.sleep(0.3)
            if self.popen.poll() is None:
                self.used = tool
                return self
            self._fh.close()
            self.note = f"{tool} exited at start ({self.popen.returncode}): {self._text()[-300:]!r}"
        raise RuntimeError(f"no wake-up probe could start: {self.note}")

    def _text(self) -> str:
        try:
            with open(self.out_path, encoding="utf-8", errors="replace") as fh:
                return fh.read()
        except OSError:
            return ""

    def stop(self) -> None:
        if self.popen is not None and self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(10.0)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def result(self) -> dict:
        text = self._text()
        m = re.search(r"#\s*policy\s+(\S+)\s+(\d+)", text)  # our probe says what it got
        if self.used == "cyclictest":
            m2 = re.search(r"P:\s*(\d+)", text)
            policy = ("SCHED_FIFO", int(m2.group(1))) if m2 else ("SCHED_FIFO?", self.priority)
        else:
            policy = (m.group(1), int(m.group(2))) if m else ("?", 0)
        return {"tool": self.used, "policy": policy[0], "priority": policy[1], "interval_us": self.interval_us,
                "note": self.note, **wakeup_stats(parse_latencies(text))}


# -- scheduling and its bound -----------------------------------------------------------------------

def _may_raise_limits() -> bool:
    """CAP_SYS_RESOURCE in this process's effective set (a lowered hard limit can be raised again)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            m = re.search(r"^CapEff:\s*([0-9a-f]+)", fh.read(), re.M)
        return bool(m) and bool(int(m.group(1), 16) >> 24 & 1)
    except OSError:  # pragma: no cover - no procfs
        return False


class rt_time_limit:  # noqa: N801 - a context manager used like a function
    """``with rt_time_limit(soft_s, hard_s):`` — RLIMIT_RTTIME for the processes started inside (they
    inherit it): a realtime (SCHED_FIFO) thread that runs ``soft_s`` of CPU without blocking gets
    SIGXCPU (which ends our nodes, cyclictest and the probe: none handles it), at ``hard_s`` SIGKILL —
    so a spinning FIFO process cannot starve the machine. Ordinary processes (this one) are not
    affected. Restored on exit; where this process could not raise a hard limit again (no
    CAP_SYS_RESOURCE) only the soft limit is set. ``limit`` is what was set (µs)."""

    def __init__(self, soft_s: float = 1.0, hard_s: float = 2.0):
        self.wanted = (int(soft_s * 1e6), int(hard_s * 1e6))
        self.limit = None
        self.saved = None

    def __enter__(self):
        import resource

        if not hasattr(resource, "RLIMIT_RTTIME"):  # pragma: no cover - not Linux
            return self
        soft, hard = self.wanted
        self.saved = resource.getrlimit(resource.RLIMIT_RTTIME)
        cur_hard = self.saved[1]
        if not _may_raise_limits():
            hard = cur_hard  # lowering it would be for good
        if cur_hard != resource.RLIM_INFINITY:
            soft, hard = min(soft, cur_hard), min(hard, cur_hard)
        try:
            resource.setrlimit(resource.RLIMIT_RTTIME, (soft, hard))
            self.limit = (soft, hard)
        except (OSError, ValueError):  # pragma: no cover - refused: the processes run unbounded
            self.saved = None
        return self

    def __exit__(self, *exc) -> None:
        import resource

        if self.saved is not None:
            try:
                resource.setrlimit(resource.RLIMIT_RTTIME, self.saved)
            except (OSError, ValueError):  # pragma: no cover - only the soft limit was lowered: always allowed
                pass


def scheduling_of(pid: int) -> dict | None:
    """{"policy": "SCHED_FIFO" | "SCHED_OTHER" | ..., "priority"} of a process's main thread, or None."""
    names = {getattr(os, n): n for n in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE")
             if hasattr(os, n)}
    try:
        pol = os.sched_getscheduler(pid)
        prio = os.sched_getparam(pid).sched_priority
    except OSError:
        return None
    return {"policy": names.get(pol, str(pol)), "priority": int(prio)}


# -- py-spy --------------------------------------------------------------------------------------

_FRAME_RX = re.compile(r"^(?P<fn>.*?) \((?P<where>[^()]*)\)$")


def _label(frame: str) -> str:
    """``func (path/to/file.py:123)`` → ``func (file.py)``; a native ``0x… (lib.so)`` → ``[lib.so]``."""
    m = _FRAME_RX.match(frame.strip())
    if not m:
        return frame.strip()
    fn, where = m.group("fn"), m.group("where")
    base = os.path.basename(where.split(":")[0])
    if fn.startswith("0x"):
        return f"[{base}]"
    return f"{fn} ({base})"


#: functions a thread blocks in: a sample with one of these on its stack is the thread waiting (py-spy
#: ``--native`` counts such samples as active; they are taken out here)
IDLE_FUNCTIONS = ("pthread_cond_timedwait", "pthread_cond_wait", "pthread_cond_clockwait", "epoll_wait",
                  "epoll_pwait", "poll", "ppoll", "__poll", "select", "pselect", "sem_wait", "sem_timedwait",
                  "sem_clockwait", "nanosleep", "clock_nanosleep", "__futex_abstimed_wait_common", "do_futex_wait",
                  "futex_wait", "recvfrom", "recv", "accept")


def _function(label: str) -> str:
    return label.split(" (", 1)[0]


def pyspy_top(raw: str, n: int = 10, thread: str | None = "MainThread") -> dict:
    """The top items of py-spy ``record --format raw --threads`` output (lines ``thread (tid): name;
    frame;...;frame count``), root frame first.

    Samples whose stack holds a blocking call (:data:`IDLE_FUNCTIONS`) are the thread waiting and are
    counted apart (``idle_fraction``). Of the others (``active``): ``self`` is where the thread was
    (the leaf frame), ``inclusive`` every function on the stack (once per sample; unresolved native
    frames and frames on ≥ 99 % of the active stacks — the node's main loop — left out), both as
    fractions of the active samples of ``thread`` (None: every thread)."""
    from collections import Counter

    own, incl = Counter(), Counter()
    total = idle = 0
    for line in raw.splitlines():
        line = line.rstrip()
        if not line or " " not in line:
            continue
        stack, _, count = line.rpartition(" ")
        try:
            c = int(count)
        except ValueError:
            continue
        head, _, rest = stack.partition(";")
        name = head.split(":", 1)[1].strip() if ":" in head else head
        if thread is not None and name != thread:
            continue
        frames = [_label(f) for f in rest.split(";") if f]
        if not frames:
            continue
        total += c
        if any(_function(f) in IDLE_FUNCTIONS for f in frames):
            idle += c
            continue
        own[frames[-1]] += c
        for f in set(frames):
            if not f.startswith("["):
                incl[f] += c
    active = total - idle
    if active <= 0:
        return {"samples": total, "active": 0, "idle_fraction": 1.0 if total else None, "self": [], "inclusive": []}
    shared = [(k, v / active) for k, v in incl.most_common() if v < 0.99 * active]
    return {"samples": total, "active": active, "idle_fraction": idle / total,
            "self": [(k, v / active) for k, v in own.most_common(n)], "inclusive": shared[:n]}
