"""ADBSMC on the paper's 2-DOF plant (Case One: w(q) + random torque, 20 % model error)."""
import numpy as np
import pytest

from adbsmc_ros.core.models import TwoLinkModel
from adbsmc_ros.offline.two_dof import run_case
from sim_bridge.two_link_plant import SimulationDiverged

T_REACH = 3.0  # s: after the initial error e(0) = [1, -0.9] has been removed (PAPER_NOTES: ~2 s)
SETTLED_ERROR_BOUND = 5e-3  # rad, max |e| for t >= 4 s: a regression guard. Measured 5.7e-4 rad;
# the ~9x margin absorbs platform round-off while failing on any real loss of convergence (the
# reconstructed SMC and T2F-SFOSMC sit at 8e-3 .. 2e-2 rad on the same case).


def sliding_bound(run, c):
    """Ultimate bound of s from the sliding dynamics: ṡ = βγ2|ė|^(γ2−1) (−c s − (k + ĥ) fal(s) + M⁻¹ ξ̃),
    so |s_i| cannot stay above sup |(M⁻¹ ξ̃)_i| / c_i (the fal term only helps). ξ̃ = lumped
    disturbance − ξ̂, from the run's recorded truth and the observer's estimate."""
    m = TwoLinkModel()
    xt = run.internals["xi_lumped"] - run.internals["xi_hat"]
    window = run.t >= T_REACH - 1.0
    Minv_xt = np.array([np.linalg.solve(m.mass_matrix(q), x) for q, x in zip(run.q[window], xt[window])])
    return np.abs(Minv_xt).max(axis=0) / np.asarray(c)


def reaches_and_stays(run, c) -> bool:
    s = run.internals["s"]
    after = run.t >= T_REACH
    return bool(np.all(np.abs(s[after]).max(axis=0) <= sliding_bound(run, c)))


@pytest.fixture(scope="module")
def adbsmc_case_one(paper_config):
    exp, gains = paper_config
    return run_case("adbsmc", "case_one", exp, gains, duration=8.0), gains["adbsmc"]["c"]


def test_reaches_the_surface_and_stays_near_it(adbsmc_case_one):
    run, c = adbsmc_case_one
    assert reaches_and_stays(run, c)
    s = np.abs(run.internals["s"])
    assert s[0].max() > 1.0, "the test must start off the surface (e(0) = [1, -0.9])"


def test_adaptive_gains_stay_nonnegative(adbsmc_case_one):
    run, _ = adbsmc_case_one
    K = run.internals["K_hat"]
    assert K.shape == (run.t.size, 3)
    assert np.all(K >= 0.0)
    assert np.all(np.isfinite(run.internals["h_hat"]))
    # the gains did adapt: ĥ rose during the initial transient (Fig. 5's description)
    assert run.internals["h_hat"].max() > 2 * run.internals["h_hat"][0]


def test_settled_error_below_bound(adbsmc_case_one):
    run, _ = adbsmc_case_one
    after = run.t >= 4.0
    assert np.abs(run.e[after]).max() < SETTLED_ERROR_BOUND


def test_flipped_reaching_sign_fails_the_same_check(paper_config):
    """Sensitivity: the paper's printed '− M τ_adp' (positive feedback) must fail the check above."""
    exp, gains = paper_config
    try:
        run = run_case("adbsmc", "case_one", exp, gains, duration=8.0, reaching_sign=-1.0)
    except SimulationDiverged:
        return  # diverged: it certainly did not reach and stay on the surface
    assert not reaches_and_stays(run, gains["adbsmc"]["c"])


def test_two_identical_runs_are_bit_identical(paper_config):
    exp, gains = paper_config
    a = run_case("adbsmc", "case_two", exp, gains, duration=2.0)
    b = run_case("adbsmc", "case_two", exp, gains, duration=2.0)
    for name in ("q", "dq", "tau", "xi"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in a.internals:
        assert np.array_equal(a.internals[name], b.internals[name]), name


def test_a_subnormal_beta_is_a_named_parameter_error_not_an_overflow():
    """β = 1.11e-308 (subnormal, inside the declared (0, ∞)): 1/(βγ2) is still finite but αγ1/(βγ2)
    overflows — a ParameterError naming both parameters, never an overflow warning or an inf gain."""
    import warnings

    from adbsmc_ros.core.controllers import make_controller
    from adbsmc_ros.core.models import TwoLinkModel
    from adbsmc_ros.core.params import ParameterError

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ParameterError, match="adbsmc.beta"):
            make_controller("adbsmc", TwoLinkModel(), {"beta": [1.11e-308] * 2, "alpha": [10.0] * 2})
