"""The realtime parameter: SCHED_FIFO and CPU affinity where permitted, else ONE warning and go on.

Each case runs in a child process (a scheduler or affinity change must not leak into pytest)."""
import json
import os
import subprocess
import sys

import pytest

from adbsmc_ros.ros.rt import apply_realtime, parse_cpus

CHILD = """
import json, os, sys, threading
from adbsmc_ros.ros.rt import apply_realtime
stop = threading.Event()
worker = threading.Thread(target=stop.wait)  # a thread that exists before the call (as DDS's do)
worker.start()
named = threading.Event()
def sender():  # a thread named like Fast DDS's asynchronous sender (prctl PR_SET_NAME = 15)
    import ctypes
    ctypes.CDLL(None).prctl(15, b"dds.asyn.0.0", 0, 0, 0)
    named.set()
    stop.wait()
asyn = threading.Thread(target=sender)
asyn.start()
named.wait()
class Log:
    def __init__(self): self.warnings = []
    def warning(self, msg): self.warnings.append(msg)
log = Log()
out = apply_realtime(int(sys.argv[1]), json.loads(sys.argv[2]), log)
out["warnings"] = log.warnings
out["policy_fifo"] = os.sched_getscheduler(0) == os.SCHED_FIFO
out["worker_fifo"] = os.sched_getscheduler(worker.native_id) == os.SCHED_FIFO
out["worker_cpus"] = sorted(os.sched_getaffinity(worker.native_id))
out["asyn_fifo"] = os.sched_getscheduler(asyn.native_id) == os.SCHED_FIFO
out["asyn_cpus"] = sorted(os.sched_getaffinity(asyn.native_id))
stop.set()
worker.join()
asyn.join()
print(json.dumps(out))
"""


def child(priority, cpus):
    r = subprocess.run([sys.executable, "-c", CHILD, str(priority), json.dumps(cpus)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_off_changes_nothing_and_warns_nothing():
    out = child(0, [])
    assert out["warnings"] == [] and out["warning"] is None
    assert out["priority"] == 0 and not out["policy_fifo"]
    assert out["cpus"] == sorted(os.sched_getaffinity(0))


def test_affinity_to_one_allowed_cpu_is_applied():
    cpu = min(os.sched_getaffinity(0))
    out = child(0, [cpu])
    assert out["cpus"] == [cpu] and out["warnings"] == []
    assert out["worker_cpus"] == [cpu], "a thread started before the call must be pinned too"
    assert out["asyn_cpus"] == [cpu], "the middleware's sender is pinned like every other thread"


def test_fifo_is_applied_or_one_warning_says_why():
    """Whether SCHED_FIFO is permitted depends on the machine: either it holds afterwards and nothing
    was warned, or it does not hold and exactly one warning names it."""
    out = child(10, [])
    if out["policy_fifo"]:
        assert out["priority"] == 10 and out["warnings"] == []
        assert out["worker_fifo"], "a thread started before the call must be SCHED_FIFO too"
        # Fast DDS's busy-retrying sender stays ordinary: at SCHED_FIFO it starved the loop (issue 16)
        assert not out["asyn_fifo"], "dds.asyn.* must not be SCHED_FIFO"
    else:
        assert out["priority"] == 0 and len(out["warnings"]) == 1
        assert "SCHED_FIFO" in out["warnings"][0]


def test_impossible_cpu_and_priority_give_one_warning_and_continue():
    bad_cpu = 4095  # beyond any CPU of these machines: never in the allowed set
    assert bad_cpu not in os.sched_getaffinity(0)
    out = child(1, [bad_cpu])
    assert len(out["warnings"]) == 1, out["warnings"]
    assert "4095" in out["warnings"][0]
    assert out["cpus"] == sorted(os.sched_getaffinity(0))  # affinity unchanged


@pytest.mark.parametrize("bad", [(-1, []), (100, []), (0, [-2])])
def test_invalid_arguments_are_errors(bad):
    with pytest.raises(ValueError):
        apply_realtime(*bad)


def test_parse_cpus():
    assert parse_cpus("") == []
    assert parse_cpus("2") == [2]
    assert parse_cpus("0, 2-3,3") == [0, 2, 3]
    for bad in ("x", "3-1", "-1", "1-"):
        with pytest.raises(ValueError):
            parse_cpus(bad)
