r"""What an NMPC answer is checked for, against the *full* problem (all K obstacles).

For a candidate z with multipliers (λ_dyn, μ, λ_x) — those IPOPT returned for the
constraints it was given, **zero for every removed obstacle** — the full NMPC's
first-order (KKT) conditions are evaluated:

* feasibility: dynamics residual :math:`\max|x_{k+1} - F(x_k, u_k)|`, bound
  violation, and the obstacle violation :math:`\max_{k,j} \max(g_{k,j}(z), 0)`
  over **every stage and every one of the K obstacles** [m²];
* stationarity: :math:`\lVert ∇f + J_{dyn}^\top λ_{dyn} + \sum_{k,j} μ_{kj}
  ∇g_{kj} + λ_x\rVert_∞`;
* dual sign: μ >= 0, and λ_x > 0 only at a finite upper bound, < 0 only at a
  finite lower bound;
* complementarity: :math:`\max |μ_{kj} g_{kj}|` and :math:`|λ_x|` times the
  distance to the bound it prices.

What a pass means
-----------------
``feasible``: z is collision-free for all K obstacles at every stage (up to the
primal tolerance) and satisfies the dynamics and bounds — a safe plan,
whatever the removal did. ``kkt``: in addition z is a first-order stationary
(KKT) point of the full NMPC. If the reduced NLP's answer is KKT for the
reduced problem and feasible for the full one, it is KKT for the full one with
zero multipliers on the removed obstacles: removal then changed nothing at that
point. This is *local* optimality only — weaker than for a convex QP, where KKT
means global optimality: the full NMPC is non-convex (an obstacle can be
passed on either side) and may have other local optima, possibly cheaper ones,
which the full IPOPT run from the same guess may or may not find (``tmpc bench
nmpc`` reports the objective gap both ways). Second-order conditions are not
checked. A merged (log-sum-exp) answer is feasible by containment but is not a
KKT point of the full problem: with μ_{kj} = ν_k w_{kj} stationarity holds, and
the complementarity residual (of order ν_k log(m)/β) measures its conservatism.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tmpc.nmpc.nlp import base_functions
from tmpc.nmpc.problem import NX, NMPCProblem, Scene
from tmpc.nmpc.solve import NMPCSolution
from tmpc.qp.certificate import PROFILES, Tolerances

__all__ = ["NMPCCertificate", "certify_nmpc", "violated_obstacles"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NMPCCertificate:
    """The full problem's KKT residuals at a candidate, and the verdict.

    Attributes
    ----------
    obstacle_violation:
        max over stages and all K obstacles of max(g_{k,j}, 0) [m²].
    worst_obstacle:
        Index of the obstacle with the largest g (-1 when K = 0).
    dynamics_residual:
        max |x_{k+1} − F(x_k, u_k)| (state units).
    bound_violation:
        Largest violation of a state or input bound.
    stationarity:
        ∞-norm of the full Lagrangian's gradient.
    dual_sign:
        Largest wrong-signed multiplier.
    complementarity:
        Largest multiplier × slack product.
    objective:
        NMPC cost at the candidate.
    bounds:
        The tolerance each residual was compared with (absolute + relative part).
    """

    obstacle_violation: float
    worst_obstacle: int
    dynamics_residual: float
    bound_violation: float
    stationarity: float
    dual_sign: float
    complementarity: float
    objective: float
    bounds: dict[str, float] = field(repr=False)

    def failures(self, first_order: bool = True) -> list[str]:
        """One sentence per condition that fails (feasibility only when not ``first_order``)."""
        names = ["obstacle_violation", "dynamics_residual", "bound_violation"]
        if first_order:
            names += ["stationarity", "dual_sign", "complementarity"]
        return [
            f"{name} {getattr(self, name):.3g} > {self.bounds[name]:.3g}"
            for name in names
            if not getattr(self, name) <= self.bounds[name]
        ]

    @property
    def feasible(self) -> bool:
        """Collision-free for all K obstacles at every stage; dynamics and bounds hold."""
        return not self.failures(first_order=False)

    @property
    def kkt(self) -> bool:
        """Feasible and a first-order (KKT) point of the full NMPC."""
        return not self.failures()


def violated_obstacles(
    problem: NMPCProblem, scene: Scene, z: FloatArray, margin: float = 0.0
) -> NDArray[np.bool_]:
    """``(K,)`` obstacles with g_{k,j}(z) > −margin at some stage (margin in m²)."""
    if scene.n_obstacles == 0:
        return np.zeros(0, dtype=bool)
    return np.asarray(problem.obstacle_values(z, scene).max(axis=0) > -margin)


def certify_nmpc(
    problem: NMPCProblem,
    scene: Scene,
    solution: NMPCSolution,
    tolerances: Tolerances | str | None = None,
) -> NMPCCertificate:
    """Check ``solution`` against the full NMPC of ``scene`` (see the module docstring)."""
    tol = _tolerances(problem, tolerances)
    base = base_functions(problem)
    z, x0, goal = solution.z, scene.initial_state, scene.goal
    n = problem.config.horizon
    g = problem.obstacle_values(z, scene)
    dyn = np.asarray(base["dynamics"](z, x0)).ravel()
    gradient = np.asarray(base["lagrangian_gradient"](z, x0, goal, solution.lam_dyn)).ravel()
    positions = problem.positions(z)
    if scene.n_obstacles:
        offsets = positions[:, None, :] - scene.centres[None, :, :]
        obstacle_term = -2.0 * np.einsum("kj,kji->ki", solution.mu, offsets)
    else:
        obstacle_term = np.zeros((n, 2))
    index = np.array([NX * k + i for k in range(n) for i in range(2)])
    gradient[index] += obstacle_term.ravel()
    gradient_scale = max(_inf(gradient), _inf(solution.lam_x))
    gradient += solution.lam_x
    bound_violation, bound_sign, bound_compl = _bound_terms(problem, z, solution.lam_x)
    objective = problem.objective(z, scene)
    max_g = float(g.max(initial=-np.inf))
    rel = tol.relative
    scale_g = float(np.max(problem.inflated_radii(scene) ** 2, initial=1.0))
    bounds = {
        "obstacle_violation": tol.primal + rel * scale_g,
        "dynamics_residual": tol.primal + rel * float(np.max(np.abs(z), initial=1.0)),
        "bound_violation": tol.primal + rel * float(np.max(np.abs(z), initial=1.0)),
        "stationarity": tol.dual + rel * gradient_scale,
        "dual_sign": tol.dual + rel * max(_inf(solution.mu), _inf(solution.lam_x)),
        "complementarity": tol.gap + rel * max(abs(objective), 1.0),
    }
    return NMPCCertificate(
        obstacle_violation=max(max_g, 0.0) if scene.n_obstacles else 0.0,
        worst_obstacle=int(np.argmax(g.max(axis=0))) if scene.n_obstacles else -1,
        dynamics_residual=_inf(dyn),
        bound_violation=bound_violation,
        stationarity=_inf(gradient),
        dual_sign=max(float(np.max(-solution.mu, initial=0.0)), bound_sign),
        complementarity=max(float(np.max(np.abs(solution.mu * g), initial=0.0)), bound_compl),
        objective=objective,
        bounds=bounds,
    )


def _bound_terms(problem: NMPCProblem, z: FloatArray, lam_x: FloatArray) -> tuple[float, ...]:
    lower, upper = problem.bounds()
    violation = float(np.max(np.maximum(lower - z, z - upper), initial=0.0))
    upper_price = np.maximum(lam_x, 0.0)
    lower_price = np.maximum(-lam_x, 0.0)
    wrong = np.concatenate([upper_price[~np.isfinite(upper)], lower_price[~np.isfinite(lower)]])
    with np.errstate(invalid="ignore"):
        compl = np.concatenate(
            [
                (upper_price * (upper - z))[np.isfinite(upper)],
                (lower_price * (z - lower))[np.isfinite(lower)],
            ]
        )
    return violation, float(np.max(wrong, initial=0.0)), float(np.max(np.abs(compl), initial=0.0))


def _tolerances(problem: NMPCProblem, tolerances: Tolerances | str | None) -> Tolerances:
    if tolerances is None:
        tolerances = problem.config.tolerances
    return PROFILES[tolerances] if isinstance(tolerances, str) else tolerances


def _inf(value: FloatArray) -> float:
    return float(np.max(np.abs(value), initial=0.0))
