"""The kernels on unaligned inputs (docs/speed.md, "The compiled path"): the hot messages are numpy views
on received CDR bytes (adbsmc_ros/ros/cdr.py), float64 at offset 4 mod 8.

Every kernel's read-only arrays are read with memcpy (adbsmc_ros/core/csrc/kmem.h), so an
unaligned C-contiguous float64 view must give what an aligned copy of it gives, bit for bit (the same
loads, the same operations); writable outputs stay aligned-only. The calls replayed are the ones the
project's own objects make (recorded on the way through an offline Panda run, a 2-DOF run and every
law), so the inputs are realistic ones; and ControlLoop / Injection given the views of a
JointStateReader must take the kernel (`gather` answers, no numpy fallback) and answer as the numpy path.
"""
from __future__ import annotations

import array
import copy
import struct

import numpy as np
import pytest

from adbsmc_ros.core import compiled
from adbsmc_ros.core.models import PANDA_ARM_JOINTS

MODULES = ("adbsmc_ros.core._kernels", "adbsmc_ros.fci._fci_kernels", "sim_bridge._plant_kernels")
PANDA_JOINTS = PANDA_ARM_JOINTS

#: per kernel, the positions of its read-only array arguments (tuples / dicts there: every array in them);
#: every other array argument is an output or an in-out buffer (aligned only)
READ_ONLY = {
    "load5": (0, 1, 2, 3, 4), "applied": (0, 1), "adbsmc_law": (0, 3, 4, 5, 6, 10), "smc_law": (0, 1, 2, 3, 4, 5),
    "aismc_law": (0, 1, 2, 3, 4, 5), "t2f_law": (0, 1, 2, 3, 4, 5, 6), "impedance_law": (0, 1, 3, 4, 5),
    "ctpd_law": (0, 1, 2, 3, 4, 5), "smooth_filter": (0, 3), "sinusoid": (1,), "two_link": (0, 1, 2),
    "gather": (0, 1), "pack": (1, 2), "rows": (2,), "put_diag": (2,), "ar1": (0, 1), "paper_w": (0,),
    "move": (0, 1, 2, 3, 4, 9),
    "begin": (0, 1, 5), "substep": (0, 1, 3, 7), "after": (0, 1, 2, 4, 5, 6, 13), "estimate": (0, 1),
    "wrench": (0, 1), "absmax": (0,), "rk4": (0, 1, 2, 3, 4),
}
KEEP = 40  # calls kept per kernel (the first ones: a law's first step, its observer's start, running cycles)

compiled_only = pytest.mark.skipif(not compiled.enabled(), reason=f"compiled path off: {compiled.why_not()}")


def unaligned(a) -> np.ndarray:
    """A read-only float64 copy of ``a`` (an array or array.array('d')) at 4 mod 8 bytes, as a CDR view."""
    a = np.asarray(a, dtype=float)
    raw = np.zeros(a.nbytes + 8, dtype=np.uint8)  # numpy's data is 16-byte aligned: raw[4:] is not 8-aligned
    u = raw[4:4 + a.nbytes].view(np.float64).reshape(a.shape)
    u[...] = a
    u.flags.writeable = False
    assert not u.flags.aligned and u.flags.c_contiguous
    return u


def _unalign_tree(v, count):
    if isinstance(v, np.ndarray) and v.dtype == np.float64 and v.size:
        count[0] += 1
        return unaligned(v)
    if isinstance(v, array.array) and v.typecode == "d" and len(v):
        count[0] += 1
        return unaligned(np.frombuffer(v, dtype=float))
    if isinstance(v, tuple):
        return tuple(_unalign_tree(x, count) for x in v)
    if isinstance(v, dict):
        return {k: _unalign_tree(x, count) for k, x in v.items()}
    return v


def same(x, y) -> bool:
    """Equal bit for bit (NaN payloads and the sign of zero included)."""
    if isinstance(x, np.ndarray):
        return (isinstance(y, np.ndarray) and x.shape == y.shape and x.dtype == y.dtype
                and np.ascontiguousarray(x).tobytes() == np.ascontiguousarray(y).tobytes())
    if isinstance(x, (tuple, list)):
        return type(x) is type(y) and len(x) == len(y) and all(same(a, b) for a, b in zip(x, y))
    if isinstance(x, dict):
        return type(y) is dict and list(x) == list(y) and all(same(x[k], y[k]) for k in x)
    if isinstance(x, float):
        return isinstance(y, float) and struct.pack("<d", x) == struct.pack("<d", y)
    return type(x) is type(y) and x == y


def _record(monkeypatch):
    """Wrap every kernel of the three modules: copies of the arguments of its first KEEP calls."""
    calls: dict[tuple[str, str], list] = {}
    for modname in MODULES:
        mod = compiled.load(modname)
        for name in [n for n in dir(mod) if not n.startswith("_") and callable(getattr(mod, n))]:
            fn = getattr(mod, name)

            def rec(*args, _fn=fn, _key=(modname, name)):
                kept = calls.setdefault(_key, [])
                if len(kept) < KEEP:
                    kept.append(copy.deepcopy(args))  # before the call: in-out buffers as the kernel found them
                return _fn(*args)

            monkeypatch.setattr(mod, name, rec)
    return calls


@compiled_only
def test_every_kernel_reads_unaligned_inputs_bit_for_bit(monkeypatch, panda_model):
    """The kernel calls of an offline Panda run (impact: controller loop, injector, FCI rules, plant,
    input checks, recording), a 2-DOF run (Case One) and every other law, each replayed twice: as made
    (aligned) and with every read-only array an unaligned read-only view. The same return value and
    every output buffer equal, bit for bit; every kernel of the three modules is among them."""
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.controllers import CONTROLLERS
    from adbsmc_ros.offline.panda import run_offline
    from adbsmc_ros.offline.two_dof import load_paper_config, run_case

    calls = _record(monkeypatch)
    run_offline("adbsmc", "impact", duration=0.05)
    exp, gains = load_paper_config()
    run_case("adbsmc", "case_one", exp, gains, duration=0.05, loop_kernel=False)  # the per-call kernels (two_link, rk4)
    setup = load_panda_setup()
    rng = np.random.default_rng(15)
    for name in CONTROLLERS:
        if name == "adbsmc":
            continue
        ctrl = setup.make_controller(name, panda_model)
        r0 = setup.reference(0.0)
        ctrl.reset(0.0, r0.q_d, r0.dq_d)
        for k in range(10):
            r = setup.reference(k * 1e-3)
            ctrl.step(k * 1e-3, r.q_d + 0.01 * rng.standard_normal(7), r.dq_d + 0.1 * rng.standard_normal(7), r)
    monkeypatch.undo()  # the replays call the kernels themselves

    kernels = {(m, n) for m in MODULES for n in dir(compiled.load(m))
               if not n.startswith("_") and callable(getattr(compiled.load(m), n))}
    assert {n for _, n in kernels} == set(READ_ONLY), "a kernel without its READ_ONLY entry"
    assert set(calls) == kernels, f"kernels no run called: {sorted(kernels - set(calls))}"
    for (modname, name), kept in sorted(calls.items()):
        fn = getattr(compiled.load(modname), name)
        for j, args in enumerate(kept):
            a, u = list(copy.deepcopy(args)), list(copy.deepcopy(args))
            count = [0]
            for i in READ_ONLY[name]:
                u[i] = _unalign_tree(u[i], count)
            assert count[0] > 0, f"{name} call {j}: no read-only array to unalign"
            ra, ru = fn(*a), fn(*u)
            assert same(ra, ru), f"{name} call {j}: returned {ra!r} aligned, {ru!r} unaligned"
            for i in range(len(args)):
                if i not in READ_ONLY[name]:
                    assert same(a[i], u[i]), f"{name} call {j}: argument {i} differs after the call"


@compiled_only
def test_outputs_stay_aligned_only_and_checks_keep_their_errors():
    """A writable output that is not aligned is a TypeError naming it (outputs are the caller's own
    buffers); wrong dtype, byte order, size or a read-only output too; an unaligned input is taken."""
    k = compiled.load("adbsmc_ros.core._kernels")
    n = 2
    X, E, nle, G, C = (np.arange(1.0, 1.0 + m) for m in (5 * n, 2 * n, n, n, 2 * n))
    outs = [np.zeros(n) for _ in range(3)]
    assert k.impedance_law(unaligned(X), unaligned(E), 1, unaligned(nle), unaligned(G), unaligned(C), *outs, False)
    raw = np.zeros(8 * n + 8, dtype=np.uint8)
    writable_unaligned = raw[4:4 + 8 * n].view(np.float64)
    assert writable_unaligned.flags.writeable and not writable_unaligned.flags.aligned
    with pytest.raises(TypeError, match="out must be a writable, aligned"):
        k.impedance_law(X, E, 1, nle, G, C, np.zeros(n), writable_unaligned, np.zeros(n), False)
    with pytest.raises(TypeError, match="nle"):
        k.impedance_law(X, E, 1, nle.astype(">f8"), G, C, *outs, False)
    with pytest.raises(TypeError, match="C must be a C-contiguous float64 array of 4 values"):
        k.impedance_law(X, E, 1, nle, G, C[:3], *outs, False)
    with pytest.raises(TypeError, match="G"):
        k.impedance_law(X, E, 1, nle, G.astype(np.float32), C, *outs, False)
    ro = np.zeros(n)
    ro.flags.writeable = False
    with pytest.raises(TypeError, match="tau_last"):
        k.impedance_law(X, E, 1, nle, G, C, np.zeros(n), np.zeros(n), ro, False)


def _cdr_states(rng, n_states):
    """Raw CDR buffers of JointStates (the robot's layout and a permuted one with two more joints) read by
    a JointStateReader: (names, t_ns, position view, velocity view, q, dq)."""
    from adbsmc_ros.ros.cdr import JointStateCodec, JointStateReader, JointStateView

    names9 = list(PANDA_JOINTS[3:]) + ["panda_finger_joint1"] + list(PANDA_JOINTS[:3]) + ["panda_finger_joint2"]
    perm = [names9.index(nm) for nm in PANDA_JOINTS]
    codecs = (JointStateCodec(PANDA_JOINTS), JointStateCodec(names9))
    reader = JointStateReader(PANDA_JOINTS)
    reader.add(codecs[1])
    out = []
    for k in range(n_states):
        q, dq = rng.uniform(-2, 2, 7), rng.uniform(-1, 1, 7)
        if k % 23 == 11:
            (q if k % 2 else dq)[k % 7] = np.nan
        c = codecs[k % 2]
        if c is codecs[0]:
            c.position[:], c.velocity[:] = q, dq
        else:
            c.position[:], c.velocity[:] = rng.uniform(-1, 1, 9), rng.uniform(-1, 1, 9)
            c.position[perm], c.velocity[perm] = q, dq
        c.set_stamp(k * 1_000_000)
        v = reader.read(c.to_bytes())
        assert isinstance(v, JointStateView) and reader.fast == k + 1  # read in place
        assert not v.position.flags.aligned and not v.velocity.flags.aligned  # the case under test
        out.append((v.name, k * 1_000_000, v.position, v.velocity, q, dq))
    return out


class _GatherSpy:
    """Forwards to the real kernel module and keeps what ``gather`` returned (-1: the numpy fallback)."""

    def __init__(self, kern):
        self._kern, self.codes = kern, []

    def __getattr__(self, name):
        return getattr(self._kern, name)

    def gather(self, *args):
        code = self._kern.gather(*args)
        self.codes.append(code)
        return code


@compiled_only
def test_control_loop_and_injection_take_the_kernel_on_raw_cdr_states(panda_model):
    """States as the nodes get them (views on raw CDR bytes, unaligned): ControlLoop and Injection read
    them with ``gather`` (it answers 1 or 0 — finite or not — never -1, the numpy fallback) and answer as
    the numpy path, bit for bit, rejecting the non-finite ones alike. A big-endian array, which the
    kernel must not reinterpret, takes the numpy path and gives the same answer too."""
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.control_loop import ControlLoop, StateRejected
    from adbsmc_ros.core.injection import Injection
    from adbsmc_ros.core.scenarios import load_scenario

    setup = load_panda_setup()
    ctrls = [setup.make_controller("adbsmc", panda_model) for _ in range(2)]  # compiled laws: the loops differ
    loops, injs = [], []
    for on, ctrl in zip((True, False), ctrls):
        before = compiled.set_enabled(on)
        try:
            loops.append(ControlLoop(ctrl, setup.reference, PANDA_JOINTS, 0.001, 900.0, 0.0))
            injs.append(Injection(load_scenario("impact", overrides={"impact_t_on": 0.05}), PANDA_JOINTS))
        finally:
            compiled.set_enabled(before)
    assert loops[0].compiled and not loops[1].compiled and injs[0].compiled and not injs[1].compiled
    spy_loop, spy_inj = _GatherSpy(loops[0]._kern), _GatherSpy(injs[0]._kern)
    loops[0]._kern, injs[0]._kern = spy_loop, spy_inj
    states = _cdr_states(np.random.default_rng(15), 200)
    bad = 0
    for names, t_ns, pos, vel, q, dq in states:
        bad += not (np.isfinite(q).all() and np.isfinite(dq).all())
        outs = []
        for loop in loops:
            try:
                outs.append(loop.answer(names, t_ns, pos, vel))
            except StateRejected as exc:
                outs.append((exc.kind, str(exc)))
        if isinstance(outs[1][0], str):
            assert outs[0] == outs[1]
        else:
            (ta, ra, ia), (tb, rb, ib) = outs
            assert same(ta, tb) and same(ia, ib) and same(ra.q_d, rb.q_d), t_ns
        got = []
        for inj in injs:
            try:
                tau, wrench, qi = inj.answer(names, t_ns, pos, vel)
                got.append((tau, qi))
            except ValueError as exc:
                got.append(str(exc))
        assert same(got[0], got[1]), t_ns
    assert bad >= 5 and loops[0].rejected["invalid"] == loops[1].rejected["invalid"] == bad
    assert loops[0].answered == loops[1].answered == len(states) - bad
    for spy in (spy_loop, spy_inj):
        assert len(spy.codes) == len(states) and -1 not in spy.codes, "a raw CDR state took the numpy fallback"
        assert spy.codes.count(0) == bad
    # a big-endian copy (not native float64): the kernel declines it, the numpy path reads it right
    names, t_ns, pos, vel, q, dq = states[-1]
    assert np.isfinite(q).all() and np.isfinite(dq).all()
    t_ns += 1_000_000
    before = len(spy_loop.codes)
    a, b = (loop.answer(names, t_ns, pos.astype(">f8"), vel.astype(">f8"))[0] for loop in loops)
    assert spy_loop.codes[before:] == [-1] and same(a, b)
