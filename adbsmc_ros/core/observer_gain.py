"""The observer gain X⁻¹ (the paper's ρ̃⁻¹, ``X_inv`` =: Y, diagonal, kg·m²/s): a bandwidth rule or the
LMI of Eq. 18.

* :func:`observer_gain_from_bandwidth` — X⁻¹ = ω_o · diag(M(q_ref)), so L = X⁻¹M⁻¹ ≈ ω_o I near q_ref.
* :func:`solve_observer_lmi` — Eq. 18 in (Y, W = ω⁻¹) with a bound Ṁ ⪯ Ψ (``psi_mode`` ``scalar``: the
  paper's ψI; ``mass``: μM(q)), jointly with the sampled-data cap Y ⪯ ω_max M(q) at every pose of a
  grid (ω_max = ``bandwidth_dt`` / control_dt); objective: the slowest observer mode as fast as
  possible, then the largest guaranteed dissipation. An infeasible set-up is diagnosed (which
  family binds, per joint).
* :func:`design_for_robot`, :func:`lmi_gain` — the design for the Panda, the FR3 or the 2-DOF arm.

The derivation, the ψ bounds and their margins, and the results: docs/observer_gain.md.
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field

import numpy as np

from adbsmc_ros.core.models import RobotModel
from adbsmc_ros.core.robots import robot_spec

__all__ = [
    "observer_gain_from_bandwidth",
    "observer_bandwidths",
    "mass_matrix_derivatives",
    "mdot_bound",
    "pose_grid",
    "LmiResult",
    "solve_observer_lmi",
    "eq18_matrix",
    "ROBOT_LIMITS",
    "LMI_DEFAULTS",
    "ROBOTS",
    "robot_model",
    "design_for_robot",
    "lmi_gain",
]

_FR3 = robot_spec("fr3")
FD_STEP = 1e-6  # rad: central-difference step for ∂M/∂q_i (M is smooth; truncation error O(h²))

# Joint boxes and velocity limits [rad, rad/s].
# panda: FCI's q̇_max (FCI.md) and the URDF's position limits (read from the model).
# fr3: Franka's published FR3 q̇_max and position limits (adbsmc_ros.core.robots, not the URDF's wider ranges).
# twolink: the paper gives none; ±π on both joints and 3 rad/s (10× the reference's peak speed
# π/12 = 0.26 rad/s, and above the fastest transient of the 2-DOF runs, measured ≈ 1.5 rad/s).
ROBOT_LIMITS = {
    "panda": {"dq_max": [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]},
    "fr3": {"dq_max": list(_FR3.dq_max), "lower": list(_FR3.q_min), "upper": list(_FR3.q_max)},
    "twolink": {"dq_max": [3.0, 3.0], "lower": [-np.pi, -np.pi], "upper": [np.pi, np.pi]},
}


def observer_gain_from_bandwidth(model: RobotModel, q_ref, bandwidth: float) -> np.ndarray:
    """X⁻¹ = ω_o · diag(M(q_ref)) [kg·m²/s] for the observer bandwidth ω_o [rad/s]."""
    if not (np.isfinite(bandwidth) and bandwidth > 0.0):
        raise ValueError(f"observer bandwidth must be finite and > 0, got {bandwidth!r}")
    q_ref = np.asarray(q_ref, dtype=float)
    if q_ref.shape != (model.n,):
        raise ValueError(f"q_ref must have shape ({model.n},), got {q_ref.shape}")
    return float(bandwidth) * np.diag(model.mass_matrix(q_ref)).copy()


def observer_bandwidths(model: RobotModel, q, X_inv) -> np.ndarray:
    """Eigenvalues of L = X⁻¹ M(q)⁻¹ [1/s], sorted (how fast ξ̂ follows ξ at q)."""
    M = model.mass_matrix(np.asarray(q, dtype=float))
    return np.sort(np.real(np.linalg.eigvals(np.diag(np.asarray(X_inv, float)) @ np.linalg.inv(M))))


def mass_matrix_derivatives(model: RobotModel, q, h: float = FD_STEP) -> np.ndarray:
    """∂M/∂q_i at q by central differences: array (n, n, n), [i] = ∂M/∂q_i [kg·m²/rad]."""
    q = np.asarray(q, dtype=float)
    out = np.empty((model.n, model.n, model.n))
    for i in range(model.n):
        e = np.zeros(model.n)
        e[i] = h
        out[i] = (model.mass_matrix(q + e) - model.mass_matrix(q - e)) / (2.0 * h)
    return out


def _inv_sqrt(M):
    w, V = np.linalg.eigh(M)
    return (V / np.sqrt(w)) @ V.T


def mdot_bound(model: RobotModel, q, dq_max, mode: str = "scalar") -> float:
    """At pose q, an upper bound over |q̇_i| ≤ dq_max_i of ‖Ṁ‖₂ (``scalar``, [kg·m²/s]) or of
    λ_max(M^{-½}ṀM^{-½}) (``mass``, [1/s]): Σ_i ‖S ∂M/∂q_i S‖₂ |q̇_i|_max with S = I or M^{-½}."""
    dM = mass_matrix_derivatives(model, q)
    S = np.eye(model.n) if mode == "scalar" else _inv_sqrt(model.mass_matrix(q))
    return float(sum(np.linalg.norm(S @ dM[i] @ S, 2) * float(dq_max[i]) for i in range(model.n)))


def pose_grid(model: RobotModel, lower, upper, n_random: int, seed: int, include=()) -> np.ndarray:
    """Poses: ``include`` (e.g. home), then ``n_random`` seeded uniform samples of the joint box."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    rng = np.random.default_rng(seed)
    rand = lower + rng.random((int(n_random), model.n)) * (upper - lower)
    inc = np.asarray(include, float).reshape(-1, model.n) if len(include) else np.zeros((0, model.n))
    return np.vstack([inc, rand])


def eq18_matrix(Y, Psi, W) -> np.ndarray:
    """The block matrix of Eq. 18, [[Y + Yᵀ − Ψ, Yᵀ], [Y, W]] (numpy, for independent checks)."""
    Y, Psi, W = np.asarray(Y, float), np.asarray(Psi, float), np.asarray(W, float)
    return np.block([[Y + Y.T - Psi, Y.T], [Y, W]])


@dataclass
class LmiResult:
    """Outcome of :func:`solve_observer_lmi` (JSON-ready through :meth:`to_json`)."""

    robot: str
    feasible: bool
    status: str
    solver: str
    psi_mode: str
    psi: float                        # ψ [kg·m²/s] (scalar) or μ [1/s] (mass)
    psi_grid_max: float               # before the margin
    psi_check_ratio: float            # max over an independent sample / max over the grid sample
    margin: float
    dq_max: list
    control_dt: float
    bandwidth_max: float              # ω_max [rad/s]
    n_poses: int
    region: float | None = None                        # None: the whole joint box; else q_home ± region [rad]
    X_inv: list = field(default_factory=list)          # Y = ρ̃⁻¹ diagonal [kg·m²/s]
    W: list = field(default_factory=list)              # ω⁻¹ (the solver's)
    omega_min_eig: float = float("nan")                # λ_min(ω) = 1 / λ_max(W) (dissipation guaranteed)
    t_min_bandwidth: float = float("nan")              # the objective: min over poses of λ_min(Y M⁻¹)
    bandwidth_home: list = field(default_factory=list)
    bandwidth_grid: dict = field(default_factory=dict)  # {min, max} of eig(Y M(q)⁻¹) over the poses
    eq18_min_eig: float = float("nan")                 # min over poses of λ_min(Eq. 18 matrix), numpy
    binding: list = field(default_factory=list)        # infeasible: which constraints bind, and why
    per_joint: list = field(default_factory=list)      # infeasible: per joint lower (LMI) vs upper (cap) bound

    def to_json(self) -> dict:
        return asdict(self)


def _cvx_solve(prob, solver):
    import cvxpy as cp

    try:
        prob.solve(solver=getattr(cp, solver))
    except cp.error.SolverError as exc:
        return f"solver_error: {exc}"
    return prob.status


def solve_observer_lmi(model: RobotModel, robot: str, q_home, lower, upper, dq_max, control_dt: float = 0.001,
                       bandwidth_dt: float = 0.3, psi_mode: str = "scalar", margin: float = 0.25,
                       n_poses: int = 60, n_check: int = 200, seed: int = 0, solver: str = "CLARABEL",
                       psi_override: float | None = None, region: float | None = None) -> LmiResult:
    """Solve Eq. 18 with the sampled-data cap for a diagonal X⁻¹ (see the module docstring).

    ``q_home`` [rad] is always a pose of the grid; ``lower``/``upper`` [rad] the joint box;
    ``dq_max`` [rad/s] the velocity limits; ``psi_override`` replaces the computed ψ (or μ);
    ``region`` [rad], when given, shrinks the box to q_home ± region (clipped to the box): the
    operating region, where ψ, the LMI and the cap are then evaluated."""
    import cvxpy as cp

    if psi_mode not in ("scalar", "mass"):
        raise ValueError(f"psi_mode must be 'scalar' or 'mass', got {psi_mode!r}")
    if not (control_dt > 0 and bandwidth_dt > 0 and margin >= 0 and n_poses >= 1):
        raise ValueError("control_dt, bandwidth_dt > 0, margin >= 0, n_poses >= 1 required")
    n = model.n
    dq_max = np.asarray(dq_max, float)
    if dq_max.shape != (n,) or np.any(dq_max <= 0):
        raise ValueError(f"dq_max must be {n} values > 0, got {dq_max!r}")
    q_home = np.asarray(q_home, float)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if region is not None:
        if not region > 0:
            raise ValueError(f"region must be > 0 rad, got {region!r}")
        lower, upper = np.maximum(lower, q_home - region), np.minimum(upper, q_home + region)
    poses = pose_grid(model, lower, upper, n_poses, seed, include=[q_home])
    check = pose_grid(model, lower, upper, n_check, seed + 1)
    grid_max = max(mdot_bound(model, q, dq_max, psi_mode) for q in poses)
    check_max = max(mdot_bound(model, q, dq_max, psi_mode) for q in check) if n_check else grid_max
    psi = float(psi_override) if psi_override is not None else (1.0 + margin) * max(grid_max, check_max)
    w_max = bandwidth_dt / control_dt
    Ms = [model.mass_matrix(q) for q in poses]

    Y = cp.Variable(n, pos=True)
    W = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    D = cp.diag(Y)

    def eq18(M):
        Psi = psi * (np.eye(n) if psi_mode == "scalar" else M)
        return cp.bmat([[2 * D - Psi, D], [D, W]]) >> 0

    lmi = [eq18(None)] if psi_mode == "scalar" else [eq18(M) for M in Ms]
    cap = [D << w_max * M for M in Ms]
    speed = [D >> t * M for M in Ms]
    prob = cp.Problem(cp.Maximize(t), lmi + cap + speed)
    status = _cvx_solve(prob, solver)
    res = LmiResult(robot, False, str(status), solver, psi_mode, psi, grid_max,
                    (check_max / grid_max) if grid_max > 0 else 1.0, margin, dq_max.tolist(), control_dt, w_max,
                    len(poses), region)
    if status in ("optimal", "optimal_inaccurate") and Y.value is not None:
        t_star = float(t.value)
        # second solve: the largest guaranteed dissipation at (almost) the same speed
        s = cp.Variable()
        prob2 = cp.Problem(cp.Minimize(s), lmi + cap + [D >> 0.999 * t_star * M for M in Ms] + [W << s * np.eye(n)])
        status2 = _cvx_solve(prob2, solver)
        if status2 not in ("optimal", "optimal_inaccurate") or Y.value is None:  # keep stage 1's
            prob.solve(solver=getattr(cp, solver))
        y = np.asarray(Y.value, float)
        Wv = np.asarray(W.value, float)
        Wv = 0.5 * (Wv + Wv.T)
        res.feasible = True
        res.X_inv = y.tolist()
        res.W = Wv.tolist()
        res.omega_min_eig = float(1.0 / np.linalg.eigvalsh(Wv).max())
        res.t_min_bandwidth = t_star
        res.bandwidth_home = observer_bandwidths(model, q_home, y).tolist()
        lam = np.concatenate([np.linalg.eigvals(np.diag(y) @ np.linalg.inv(M)).real for M in Ms])
        res.bandwidth_grid = {"min": float(lam.min()), "max": float(lam.max())}
        Psis = [psi * np.eye(n)] if psi_mode == "scalar" else [psi * M for M in Ms]
        res.eq18_min_eig = float(min(np.linalg.eigvalsh(eq18_matrix(np.diag(y), P, Wv)).min() for P in Psis))
        return res
    # infeasible (or failed): which family binds?
    res.binding = _diagnose(cp, n, lmi, cap, speed, t, solver)
    # per joint: Eq. 18 needs 2 Y_ii − Ψ_ii > 0 (diagonal of the (1,1) block, PSD ⇒ ≥ 0) at every pose;
    # the cap needs Y_ii ≤ ω_max / (M(q)⁻¹)_ii at every pose.
    need = [0.5 * psi * (1.0 if psi_mode == "scalar" else max(M[i, i] for M in Ms)) for i in range(n)]
    allow = [w_max / max(np.linalg.inv(M)[i, i] for M in Ms) for i in range(n)]
    res.per_joint = [{"joint": model.joint_names[i], "eq18_needs_X_inv_above": float(need[i]),
                      "cap_allows_X_inv_below": float(allow[i]), "conflict": bool(need[i] >= allow[i])} for i in range(n)]
    bad = [pj["joint"] for pj in res.per_joint if pj["conflict"]]
    if bad:
        res.binding.append(f"per joint, Eq. 18's lower bound on X_inv exceeds the {w_max:g} rad/s bandwidth cap on: "
                           + ", ".join(bad))
    return res


def _diagnose(cp, n, lmi, cap, speed, t, solver) -> list[str]:
    """Drop each constraint family in turn (feasibility problems): the families whose removal makes
    the problem feasible are the binding ones."""
    ok = {}
    for name, cons in (("eq18", cap + speed), ("bandwidth_cap", lmi + speed)):
        st = _cvx_solve(cp.Problem(cp.Minimize(0), cons + [t >= 0]), solver)
        ok[name] = st in ("optimal", "optimal_inaccurate")
    out = []
    if ok["eq18"] and ok["bandwidth_cap"]:
        out.append("jointly infeasible: Eq. 18 (Y + Yᵀ − Ψ − Yᵀ ω Y ⪰ 0) and the bandwidth cap (Y ⪯ ω_max M(q)) "
                   "are each feasible alone, not together")
    elif ok["eq18"]:
        out.append("Eq. 18 binds: without it the bandwidth cap is feasible")
    elif ok["bandwidth_cap"]:
        out.append("the bandwidth cap binds: without it Eq. 18 is feasible")
    else:
        out.append("each family is infeasible on its own")
    return out


# -- per-robot defaults -----------------------------------------------------------------------------

PANDA_HOME = (0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397)
TWOLINK_HOME = (np.pi / 2, 0.0)  # q_d(0) of the paper's reference (cos(π/2 + π/2)… = (−1, 1) rad at t = 0 is
#                                  on the grid anyway; M depends on q2 only)

# The design each robot uses for ``observer_gain: lmi`` (documented in docs/observer_gain.md):
# twolink: the paper's scalar ψ over the whole box; panda/fr3: the scalar ψ is infeasible (the wrist),
# so ψ I → μ M(q) over the operating region home ± 0.3 rad (the reference swings ±0.2 rad).
LMI_DEFAULTS = {
    "twolink": {"psi_mode": "scalar", "region": None, "bandwidth_dt": 0.3},
    "panda": {"psi_mode": "mass", "region": 0.3, "bandwidth_dt": 0.3},
    "fr3": {"psi_mode": "mass", "region": 0.3, "bandwidth_dt": 0.3},
}
ROBOTS = ("twolink", "panda", "fr3")


def fr3_model_armature() -> tuple[float, ...]:
    """The FR3 controller model's reflected rotor inertia [kg·m²]: ``model_armature`` of config/fr3.yaml
    (Franka's FR3 rotor inertias; the URDF carries none, and without them the wrist's link-only
    inertia puts the observer's eig(L) beyond what the 1 kHz loop holds)."""
    from adbsmc_ros.core.params import config_path, load_param_file

    return tuple(float(a) for a in load_param_file(config_path("fr3"))["model_armature"])


def robot_model(robot: str) -> RobotModel:
    """The controller's nominal model of ``robot``: the 2-DOF arm, the Panda (example-robot-data, no
    armature, as config/panda.yaml) or the FR3 (adbsmc_ros/models/fr3.urdf with config/fr3.yaml's
    ``model_armature``, the model the FR3 controller uses)."""
    if robot == "twolink":
        from adbsmc_ros.core.models import TwoLinkModel

        return TwoLinkModel()
    if robot == "panda":
        from adbsmc_ros.core.models import PinocchioModel

        return PinocchioModel()
    if robot == "fr3":
        from adbsmc_ros.core import robots

        return robots.robot_model(robots.robot_spec("fr3"), fr3_model_armature())
    raise ValueError(f"unknown robot {robot!r}; allowed: {', '.join(ROBOTS)}")


def _model_key(model) -> tuple:
    """What distinguishes two nominal models of one robot in the design cache (URDF, joints, armature)."""
    if model is None:
        return ()
    pin_model = getattr(model, "model", None)
    arm = tuple(np.round(np.asarray(pin_model.armature, float), 12)) if hasattr(pin_model, "armature") else ()
    return (type(model).__name__, getattr(model, "urdf_path", None), tuple(getattr(model, "joint_names", ())), arm)


_DESIGNS: dict = {}


def design_for_robot(robot: str, model: RobotModel | None = None, q_home=None, **overrides) -> LmiResult:
    """Solve Eq. 18 for ``robot`` with its defaults (:data:`LMI_DEFAULTS`), ``overrides`` win.

    ``model`` must be the robot's nominal model (default: :func:`robot_model`); results are cached per
    process by (robot, model, q_home, overrides), so configs, the command and tests share one solve."""
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; allowed: {', '.join(ROBOTS)}")
    if q_home is None:
        q_home = TWOLINK_HOME if robot == "twolink" else PANDA_HOME
    model = model or robot_model(robot)
    key = (robot, _model_key(model), tuple(np.round(np.asarray(q_home, float), 12)),
           tuple(sorted(overrides.items())))
    if key in _DESIGNS:
        return copy.deepcopy(_DESIGNS[key])
    opts = dict(LMI_DEFAULTS[robot])
    opts.update({k: v for k, v in overrides.items()})
    lim = ROBOT_LIMITS[robot]
    lower = lim.get("lower", getattr(model, "lower", None))
    upper = lim.get("upper", getattr(model, "upper", None))
    res = solve_observer_lmi(model, robot, q_home, lower, upper, lim["dq_max"], **opts)
    _DESIGNS[key] = copy.deepcopy(res)
    return res


def lmi_gain(robot: str, model: RobotModel | None = None, q_home=None, **overrides) -> np.ndarray:
    """X⁻¹ from :func:`design_for_robot` (cached per process); raises ValueError when infeasible."""
    res = design_for_robot(robot, model, q_home, **overrides)
    if not res.feasible:
        raise ValueError(f"observer_gain: lmi is infeasible for {robot}: {'; '.join(res.binding)}")
    return np.asarray(res.X_inv, float)
