"""The disturbance injector's memory stays flat however long it runs (issue 15: its RSS grew 3.6 MB
over the bench's 60 s realtime run — RandomTorque kept every sample it had drawn, 56 B per step).

The injector's cycle is driven in-process, N states in a row (``Injection.answer`` alone, and the node's
own raw-state callback with its real rclpy publishers), and tracemalloc's traced memory after a warm-up
must grow by less than :data:`GROWTH_BOUND`: a leak of one small Python object per cycle (a float is
24 B) over :data:`N_CYCLES` cycles is ~0.2 MB, twelve times the bound. Nothing here depends on time or
load: the count of cycles is fixed, memory is counted by allocation, not sampled.
"""
from __future__ import annotations

import gc
import tracemalloc

import numpy as np
import pytest

from adbsmc_ros.core.disturbances import RandomTorque
from adbsmc_ros.core.injection import Injection
from adbsmc_ros.core.scenarios import load_scenario
from adbsmc_ros.core.models import PANDA_ARM_JOINTS

JOINTS = list(PANDA_ARM_JOINTS)
DT_NS = 1_000_000
#: cycles measured after the warm-up: one RandomTorque window, so that the generator draws (and drops) two
#: chunks in the measured span
N_CYCLES = RandomTorque.WINDOW
#: cycles before the first measurement (imports, caches, the first chunk drawn, the node's first publish)
WARMUP = RandomTorque.CHUNK
#: traced growth allowed over N_CYCLES [bytes] (measured here: ~100 B): room for an allocator's or a dict's
#: occasional resize, far below one leaked 24-byte float per cycle (N_CYCLES * 24 B ≈ 197 kB, twelve times
#: the bound) or the old 56 B per step (459 kB)
GROWTH_BOUND = 16 * 1024


def _traced_growth(cycle, warmup: int = WARMUP, n: int = N_CYCLES) -> int:
    """Traced bytes after ``warmup`` + ``n`` calls of ``cycle(k)`` minus those after the warm-up alone."""
    tracemalloc.start()
    try:
        for k in range(warmup):
            cycle(k)
        gc.collect()
        before = tracemalloc.get_traced_memory()[0]
        for k in range(warmup, warmup + n):
            cycle(k)
        gc.collect()
        return tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()


def _state(k: int):
    """A plausible state for step k: positions and velocities that move (no cache can hold them)."""
    q = 0.1 * np.sin(1e-3 * k + np.arange(7))
    return q, 0.01 * np.cos(1e-3 * k + np.arange(7))


@pytest.mark.parametrize("name", ["impact", "w_q"])
def test_injection_memory_is_flat_over_many_cycles(name):
    """``Injection.answer`` per step, N_CYCLES steps: traced memory grows by less than GROWTH_BOUND."""
    inj = Injection(load_scenario(name), JOINTS)
    names = tuple(JOINTS)

    def cycle(k):
        q, dq = _state(k)
        tau, wrench, _ = inj.answer(names, k * DT_NS, q, dq)
        assert tau.shape == (7,)

    growth = _traced_growth(cycle)
    assert growth < GROWTH_BOUND, f"{name}: traced memory grew {growth} B over {N_CYCLES} cycles"


def test_the_bound_catches_a_leak_of_one_float_per_cycle():
    """The same measurement sees a leak of one float per cycle (the check can fail)."""
    kept = []
    growth = _traced_growth(lambda k: kept.append(float(k) + 0.5))
    assert growth > 10 * GROWTH_BOUND


def test_injector_node_callback_memory_is_flat(monkeypatch):
    """The node's own path — raw state in, CDR read in place, scenario, torque bytes and the wrench on change
    published through its real rclpy publishers — N_CYCLES states (the impact's wrench pulse among them)."""
    import rclpy

    from adbsmc_ros.nodes.injector_node import InjectorNode
    from adbsmc_ros.ros.cdr import JointStateCodec

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")  # a participant that talks to nobody
    rclpy.init(args=["injector", "--ros-args", "-p", "scenario:=impact"])
    try:
        obj = InjectorNode()
        codec = JointStateCodec(JOINTS)
        t_on = int(round(obj.scenario.params.impact_t_on * 1e3))  # the impact's first step

        def cycle(k):
            # the measured span starts 100 steps before the impact: its wrench pulse (sent on change) is inside
            step = k + t_on - WARMUP - 100
            q, dq = _state(step)
            codec.position[:], codec.velocity[:] = q, dq
            codec.set_stamp(step * DT_NS)
            obj._on_raw_state(codec.to_bytes())

        try:
            growth = _traced_growth(cycle)
            assert obj.answered == WARMUP + N_CYCLES and obj.invalid == obj.stale == 0
            assert obj.state_reader.fast == WARMUP + N_CYCLES  # every state read in place
            assert obj.wrenches_sent > 10  # the pulse was published, step by step
            assert growth < GROWTH_BOUND, f"traced memory grew {growth} B over {N_CYCLES} node cycles"
        finally:
            obj.node.destroy_node()
    finally:
        rclpy.shutdown()


def _slow_stream(std, bandwidth, seed, dt, n_samples):
    """RandomTorque's samples 0..n_samples-1 the plain way: the whole stream drawn at once, the recursion in
    Python (the definition: x_0 ~ N(0, 1), x_{k+1} = a x_k + sqrt(1 - a²) w_k, sample k = std · x_k)."""
    std = np.asarray(std, float)
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(std.size)
    w = rng.standard_normal((n_samples, std.size))
    a = np.exp(-2.0 * np.pi * bandwidth * dt)
    b = np.sqrt(1.0 - a * a)
    out = np.empty((n_samples, std.size))
    for k in range(n_samples):
        out[k] = x
        x = a * x + b * w[k]
    return std * out


class _SmallWindow(RandomTorque):
    """The same generator with a small window: its drops, chunk boundaries and replays within a few hundred samples."""

    WINDOW = 64
    CHUNK = 24


@pytest.mark.parametrize("cls,compiled", [(RandomTorque, True), (_SmallWindow, True), (_SmallWindow, False)])
def test_random_torque_is_bounded_and_keeps_its_stream(cls, compiled):
    """A bounded window (WINDOW samples, whatever was queried) and the same values as the whole stream: in
    order, in random order, behind the window (replayed from the seed) and as a table."""
    std, bw, seed, dt = [0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1], 5.0, 1, 1e-3
    n = 3 * cls.WINDOW
    want = _slow_stream(std, bw, seed, dt, n)
    rt = cls(std, bw, seed, dt)
    if not compiled:
        rt._kern = None
    elif rt._kern is None:
        pytest.skip("the compiled kernels are not built")
    for k in range(n):  # (bit for bit: the recursion is the same operations in C and numpy)
        np.testing.assert_array_equal(rt(k * dt), want[k])
    assert rt._values.shape == (cls.WINDOW, 7)  # what it holds: the window, not the n samples
    rng = np.random.default_rng(3)
    ks = np.concatenate([rng.integers(0, n, 100), [0, n - 1, 1, n - cls.WINDOW - 1, n - 2]])
    for k in ks:
        np.testing.assert_array_equal(rt(k * dt), want[k])
    ks = rng.integers(0, n, 1000)
    np.testing.assert_array_equal(rt.table(ks * dt), want[ks])
    np.testing.assert_array_equal(cls(std, bw, seed, dt).table(np.arange(n) * dt), want)
    assert rt._values.shape == (cls.WINDOW, 7)
