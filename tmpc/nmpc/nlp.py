r"""CasADi NLPs of the obstacle NMPC, solved by IPOPT.

Three kinds share the cost, dynamics and bounds of :mod:`tmpc.nmpc.problem`
and differ in their obstacle rows:

``plain``
    N·C rows :math:`μ_j\bigl((r_j+δ)^2 - \lVert p_k - c_j\rVert^2\bigr) + μ_j - 1 \le 0`,
    stage-major (row ``k·C + j``), for C obstacle *slots* with masks μ_j ∈ {0, 1}:
    a slot with μ_j = 1 is the obstacle's constraint, an empty slot the constant
    −1 ≤ 0. One solver per capacity C serves every obstacle set of size <= C, so
    a reduced NMPC never waits for CasADi to build a new NLP; the full NMPC of K
    obstacles uses C = K exactly.
``lse``
    N rows, the per-stage merge :math:`\mathrm{LSE}_β` of the slots
    (:mod:`tmpc.nmpc.obstacles.lse`), CasADi-symbolic (compiled SX, CPU);
    empty slots enter as −1000 m²: below any obstacle within 31 m of the
    robot, so their weight is nil (exponentials are clamped at e^{−50} of the
    largest term, :data:`~tmpc.nmpc.obstacles.lse.CUTOFF`), and since an extra
    term can only raise LSE, a slot never loosens the merged constraint.
``lse-torch``
    N rows, the same merge evaluated by a batched PyTorch
    :class:`~tmpc.nmpc.obstacles.lse.LSEEvaluator` (CPU or CUDA) through CasADi
    callbacks; the obstacles live in the evaluator (no capacity), and IPOPT gets
    hand-assembled ``jac_g`` and ``hess_lag`` functions.

Parameters ``p``: ``[x_0 (4), goal (2)]`` followed, for ``plain`` and ``lse``,
by the slots ``[centres (2C, row-major), r_j + δ (C), masks (C)]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi
import numpy as np
from numpy.typing import NDArray

from tmpc.errors import ConfigError
from tmpc.nmpc.obstacles.lse import MASKED_OFFSET, LSEEvaluator, lse_casadi
from tmpc.nmpc.problem import NU, NX, NMPCProblem, Scene

__all__ = ["KINDS", "NLP", "base_functions", "build_nlp", "ipopt_options", "slot_parameters"]

FloatArray = NDArray[np.float64]

#: The obstacle-row kinds :func:`build_nlp` knows.
KINDS = ("plain", "lse", "lse-torch")

#: IPOPT options added for warm starts (primal and dual guess of a previous solve).
WARM_OPTIONS = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-6,
    "warm_start_bound_frac": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "warm_start_slack_bound_frac": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
}


@dataclass(eq=False)
class NLP:
    """A built NLP: IPOPT solvers (cold and warm) and the layout of its rows.

    Attributes
    ----------
    kind:
        One of :data:`KINDS`.
    capacity:
        Obstacle slots C (``plain`` and ``lse``); 0 for ``lse-torch``.
    cold, warm:
        ``casadi.nlpsol`` functions; ``warm`` also takes the multipliers.
    n_obstacle_rows:
        Rows after the 4N dynamics rows: N·C, N or 0.
    evaluator:
        The PyTorch evaluator of ``lse-torch`` (``None`` otherwise).
    keepalive:
        Callbacks the solvers call (CasADi holds no reference to them).
    """

    kind: str
    capacity: int
    cold: Any
    warm: Any
    n_obstacle_rows: int
    evaluator: LSEEvaluator | None = None
    keepalive: tuple[Any, ...] = field(default=(), repr=False)

    def constraint_bounds(self, horizon: int) -> tuple[FloatArray, FloatArray]:
        """``lbg``, ``ubg``: dynamics rows equal 0, obstacle rows <= 0."""
        lower = np.concatenate([np.zeros(NX * horizon), np.full(self.n_obstacle_rows, -np.inf)])
        return lower, np.zeros(NX * horizon + self.n_obstacle_rows)


def ipopt_options(problem: NMPCProblem, warm: bool = False) -> dict[str, Any]:
    """nlpsol options: silent IPOPT with the config's settings (and warm-start ones)."""
    options: dict[str, Any] = {"print_time": False, "calc_lam_p": False}
    settings = {**problem.config.ipopt, **(WARM_OPTIONS if warm else {})}
    settings.update({"print_level": 0, "sb": "yes"})
    options.update({f"ipopt.{name}": value for name, value in settings.items()})
    return options


def _symbols(problem: NMPCProblem, kind: Any) -> dict[str, Any]:
    """Decision vector, x_0, goal, cost, dynamics rows and positions, in SX or MX."""
    c, n = problem.config, problem.config.horizon
    z = kind.sym("z", problem.n_decision)
    x0, goal = kind.sym("x0", NX), kind.sym("goal", 2)
    states = casadi.reshape(z[: NX * n], NX, n)
    inputs = casadi.reshape(z[NX * n :], NU, n)
    step = _rk4(problem)
    previous = casadi.horzcat(x0, states[:, : n - 1])
    dynamics = casadi.vec(states - step.map(n)(previous, inputs))
    offset = states[:2, :] - casadi.repmat(goal, 1, n)
    dist2 = casadi.sum1(offset**2)
    cost = (
        c.position_weight * casadi.sum2(dist2)
        + c.accel_weight * casadi.sumsqr(inputs[0, :])
        + c.turn_rate_weight * casadi.sumsqr(inputs[1, :])
        + c.terminal_weight * dist2[n - 1]
    )
    return {"z": z, "x0": x0, "goal": goal, "cost": cost, "dyn": dynamics, "pos": states[:2, :]}


def _rk4(problem: NMPCProblem) -> casadi.Function:
    h = problem.config.sampling_period
    x, u = casadi.SX.sym("x", NX), casadi.SX.sym("u", NU)

    def f(s: Any) -> Any:
        return casadi.vertcat(s[3] * casadi.cos(s[2]), s[3] * casadi.sin(s[2]), u[1], u[0])

    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return casadi.Function("rk4", [x, u], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def base_functions(problem: NMPCProblem) -> dict[str, casadi.Function]:
    """SX functions of the obstacle-free part (cached on ``problem``).

    ``cost(z, x0, goal)``, ``dynamics(z, x0)`` (4N rows), ``dynamics_jacobian``,
    ``lagrangian_gradient(z, x0, goal, λ_dyn) = ∇f + J_dynᵀ λ_dyn`` and
    ``hessian(z, x0, goal, σ, λ_dyn) = ∇²(σ f + λ_dynᵀ dyn)``.
    """
    cached = getattr(problem, "_casadi_base", None)
    if cached is not None:
        return dict(cached)
    s = _symbols(problem, casadi.SX)
    z, x0, goal = s["z"], s["x0"], s["goal"]
    lam = casadi.SX.sym("lam_dyn", NX * problem.config.horizon)
    sigma = casadi.SX.sym("sigma")
    lagrangian = s["cost"] + casadi.dot(lam, s["dyn"])
    functions = {
        "cost": casadi.Function("cost", [z, x0, goal], [s["cost"]]),
        "dynamics": casadi.Function("dynamics", [z, x0], [s["dyn"]]),
        "dynamics_jacobian": casadi.Function(
            "dynamics_jacobian", [z, x0], [casadi.jacobian(s["dyn"], z)]
        ),
        "lagrangian_gradient": casadi.Function(
            "lagrangian_gradient", [z, x0, goal, lam], [casadi.gradient(lagrangian, z)]
        ),
        "hessian": casadi.Function(
            "hessian",
            [z, x0, goal, sigma, lam],
            [casadi.hessian(sigma * s["cost"] + casadi.dot(lam, s["dyn"]), z)[0]],
        ),
    }
    problem._casadi_base = functions  # type: ignore[attr-defined]
    return dict(functions)


def slot_parameters(problem: NMPCProblem, scene: Scene, capacity: int) -> FloatArray:
    """``p`` of a ``plain``/``lse`` NLP: x_0, goal and the scene's obstacles in C slots."""
    m = scene.n_obstacles
    if m > capacity:
        raise ConfigError(f"{m} obstacles do not fit {capacity} slots; build a larger NLP")
    centres = np.zeros((capacity, 2))
    radii = np.zeros(capacity)
    mask = np.zeros(capacity)
    centres[:m], radii[:m], mask[:m] = scene.centres, problem.inflated_radii(scene), 1.0
    return np.concatenate([scene.initial_state, scene.goal, centres.ravel(), radii, mask])


def _slot_rows(problem: NMPCProblem, s: dict[str, Any], capacity: int, merged: bool) -> tuple:
    centres = casadi.SX.sym("centres", 2, capacity)  # column j = c_j (filled row-major)
    radii = casadi.SX.sym("radii", capacity)
    mask = casadi.SX.sym("mask", capacity)
    rows = []
    for k in range(problem.config.horizon):
        dx = s["pos"][0, k] - centres[0, :].T
        dy = s["pos"][1, k] - centres[1, :].T
        g = radii**2 - dx**2 - dy**2
        if merged:
            rows.append(lse_casadi(mask * g - (1 - mask) * MASKED_OFFSET, problem.config.beta))
        else:
            rows.append(mask * g + mask - 1)
    slots = casadi.vertcat(casadi.vec(centres), radii, mask)
    return casadi.vertcat(*rows), slots


def build_nlp(
    problem: NMPCProblem, kind: str = "plain", capacity: int = 0, device: str = "cpu"
) -> NLP:
    """The IPOPT solvers of one NLP kind (see the module docstring)."""
    if kind not in KINDS:
        raise ConfigError(f"NLP kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if kind == "lse-torch":
        return _build_torch(problem, device)
    if capacity < 0 or (kind == "lse" and capacity == 0):
        raise ConfigError(f"a {kind!r} NLP needs capacity >= {int(kind == 'lse')}, got {capacity}")
    s = _symbols(problem, casadi.SX)
    if capacity:
        rows, slots = _slot_rows(problem, s, capacity, merged=kind == "lse")
        g = casadi.vertcat(s["dyn"], rows)
        p = casadi.vertcat(s["x0"], s["goal"], slots)
    else:
        rows, g, p = casadi.DM(0, 1), s["dyn"], casadi.vertcat(s["x0"], s["goal"])
    nlp = {"x": s["z"], "p": p, "f": s["cost"], "g": g}
    cold = casadi.nlpsol(f"nmpc_{kind}_{capacity}", "ipopt", nlp, ipopt_options(problem))
    warm = casadi.nlpsol(f"nmpc_{kind}_{capacity}_warm", "ipopt", nlp, ipopt_options(problem, True))
    return NLP(kind, capacity, cold, warm, rows.shape[0])


def _build_torch(problem: NMPCProblem, device: str) -> NLP:
    from tmpc.nmpc.obstacles.callback import (
        MergedGradient,
        MergedHessian,
        MergedValue,
        stage_block_hessian,
        stage_block_jacobian,
    )

    n, nz = problem.config.horizon, problem.n_decision
    evaluator = LSEEvaluator(problem.config.beta, device)
    value = MergedValue("lse_value", evaluator, n)
    gradient = MergedGradient("lse_gradient", evaluator, n)
    hessian = MergedHessian("lse_hessian", evaluator, n)
    base = base_functions(problem)
    z, p = casadi.MX.sym("z", nz), casadi.MX.sym("p", NX + 2)
    x0, goal = p[:NX], p[NX:]
    lam_f, lam_g = casadi.MX.sym("lam_f"), casadi.MX.sym("lam_g", NX * n + n)
    positions = z[np.array([NX * k + i for k in range(n) for i in range(2)])]
    dyn = base["dynamics"](z, x0)
    g = casadi.vertcat(dyn, value(positions))
    jac = casadi.vertcat(
        base["dynamics_jacobian"](z, x0),
        casadi.sparsity_cast(gradient(positions), stage_block_jacobian(n, nz, NX)),
    )
    jac_g = casadi.Function("nlp_jac_g", [z, p], [g, jac], ["x", "p"], ["g", "jac_g_x"])
    hess = base["hessian"](z, x0, goal, lam_f, lam_g[: NX * n]) + casadi.sparsity_cast(
        hessian(positions, lam_g[NX * n :]), stage_block_hessian(n, nz, NX)
    )
    hess_lag = casadi.Function(
        "nlp_hess_l",
        [z, p, lam_f, lam_g],
        [casadi.triu(hess)],
        ["x", "p", "lam_f", "lam_g"],
        ["hess_gamma_x_x"],
    )
    nlp = {"x": z, "p": p, "f": base["cost"](z, x0, goal), "g": g}
    solvers = []
    for warm in (False, True):
        options = {**ipopt_options(problem, warm), "jac_g": jac_g, "hess_lag": hess_lag}
        solvers.append(casadi.nlpsol(f"nmpc_lse_torch_{warm}", "ipopt", nlp, options))
    keep = (value, gradient, hessian, jac_g, hess_lag)
    return NLP("lse-torch", 0, solvers[0], solvers[1], n, evaluator, keep)
