"""mujoco_bridge's command_delay_cycles: the ros2_control chain's extra cycle(s), as a delay line."""
import numpy as np
from numpy.testing import assert_array_equal

from sim_bridge.mujoco_backend import CommandDelay, MujocoBackend


def test_delay_line_shifts_commands_and_misses():
    d = CommandDelay(2)
    a, b, c = np.full(7, 1.0), np.full(7, 2.0), np.full(7, 3.0)
    out = [d.push(x) for x in (a, None, b, c, None)]
    assert out[0] is None and out[1] is None
    assert_array_equal(out[2], a)
    assert out[3] is None  # the miss comes out two cycles later
    assert_array_equal(out[4], b)
    d0 = CommandDelay(0)
    assert d0.push(a) is a


def test_backend_with_delay_equals_backend_fed_the_shifted_commands():
    """Identity: a backend delaying by d cycles runs exactly like an undelayed one whose command
    stream starts d cycles late (no command in those cycles). Commands: a smooth small torque."""
    rng = np.random.default_rng(3)
    taus = [np.zeros(7)] + [0.3 * np.sin(0.01 * k + np.arange(7)) + 0.01 * rng.standard_normal(7)
                            for k in range(1, 400)]
    for delay in (1, 2):
        late = MujocoBackend({"command_delay_cycles": delay})
        ref = MujocoBackend({})
        stream = [None] * delay + taus
        for k in range(len(taus)):
            late.read()
            ref.read()
            e1 = late.write(taus[k])
            e2 = ref.write(stream[k])
            assert e1 == e2
            assert_array_equal(late.read().q, ref.read().q, err_msg=f"delay {delay}, cycle {k}")
        assert late.mode() == ref.mode() == "Move"


def _drive(backend, taus, dist):
    """Feed commands and joint disturbances; the trajectory (q, dq, tau_J, truth per cycle) as one array."""
    out = []
    for k, tau in enumerate(taus):
        backend.read()
        backend.set_disturbance_torque(dist[k])
        backend.write(tau)
        st = backend.read()
        out.append(np.concatenate([st.q, st.dq, st.tau_J, backend.external_torque_truth()]))
    return np.array(out)


def test_backend_reset_equals_a_fresh_backend():
    """MujocoBackend.reset after a run (a disturbance and a wrench held, commands in the delay line) with
    another q0, friction φ1 and delay: the next run equals a freshly built backend's bit for bit."""
    import pytest

    from adbsmc_ros.core.params import ParameterError
    from sim_bridge.panda_plant import GAZ_PHI1

    rng = np.random.default_rng(5)
    taus = [np.zeros(7)] + [0.3 * np.sin(0.01 * k + np.arange(7)) + 0.01 * rng.standard_normal(7)
                            for k in range(1, 300)]
    dist = [0.2 * rng.standard_normal(7) for _ in taus]
    used = MujocoBackend({"command_delay_cycles": 2})
    _drive(used, taus, dist)
    used.set_disturbance_wrench(("panda_hand", np.array([5.0, 0.0, 0.0]), np.zeros(3)))
    q0 = [0.1, -0.6, 0.0, -2.2, 0.0, 1.6, 0.7]
    phi1 = (0.7 * np.asarray(GAZ_PHI1)).tolist()
    used.reset(q0=q0, friction_phi1=phi1, command_delay_cycles=1)
    assert used.mode() == "Idle" and used.read().time_ns == 0 and used.counters()["commands_received"] == 0
    fresh = MujocoBackend({"q0": q0, "friction_phi1": phi1, "command_delay_cycles": 1})
    assert_array_equal(_drive(used, taus, dist), _drive(fresh, taus, dist))
    assert used.mode() == "Move"
    # what a reset cannot take: a q0 outside the joint limits, a negative delay, negative friction
    for bad in ({"q0": [5.0] * 7}, {"command_delay_cycles": -1}, {"friction_phi1": [-1.0] * 7}):
        with pytest.raises(ParameterError):
            used.reset(**bad)
