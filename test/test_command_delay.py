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
