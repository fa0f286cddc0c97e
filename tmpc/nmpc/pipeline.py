"""Learned constraint removal for the obstacle NMPC: predict → reduce → solve → verify → repair.

:class:`RemovalNMPC` holds a predictor (``scene -> (K,) keep mask``) and solves

1. the *reduced* NMPC with only the predicted obstacles (optionally merged per
   stage by log-sum-exp, :mod:`tmpc.nmpc.obstacles.lse`);
2. verifies the answer against **all K obstacles at every stage**
   (:func:`tmpc.nmpc.verify.certify_nmpc`);
3. when an obstacle is violated, adds it — and every removed obstacle with
   g > −``repair_margin`` at that answer — and solves again, at most
   ``max_repair_rounds`` times;
4. otherwise, or when IPOPT fails on a reduced problem, solves the full NMPC.
   When the *merged* reduced NLP fails (its feasible set is smaller, so a
   narrow passage can close), the same obstacles are first solved unmerged
   (outcome ``unmerged``).

An answer is returned as ``reduced``/``repaired`` only when its certificate
passes: for the unmerged NLP the full problem's KKT conditions (feasible for
all K obstacles and first-order stationary, removed obstacles priced at 0);
for the merged NLP feasibility for all K obstacles (it cannot be a KKT point
of the full problem, see :mod:`tmpc.nmpc.verify`). What that certifies is
local: see :mod:`tmpc.nmpc.verify` for what it does and does not imply.

Repairs re-solve from the zero-input rollout, not from the rejected answer:
measured on 30 repair solves (K ∈ {10, 50}, default config), IPOPT took 26
iterations on average from the rollout, 32 from the previous primal point and
43 from the previous primal and dual point (``NMPCSolver.solve(warm_start=)``),
with more failures, because the rejected trajectory runs through the obstacle
being added.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import ConfigError
from tmpc.nmpc.problem import NMPCProblem, Scene
from tmpc.nmpc.solve import MERGES, NMPCSolution, NMPCSolver
from tmpc.nmpc.verify import NMPCCertificate, certify_nmpc, violated_obstacles

__all__ = [
    "OUTCOMES",
    "PipelineConfig",
    "PipelineResult",
    "Predictor",
    "ReachPredictor",
    "RemovalNMPC",
    "solve_full",
]

#: A predictor maps a scene to a ``(K,)`` boolean mask of the obstacles to keep.
Predictor = Callable[[Scene], NDArray[np.bool_]]

#: How a pipeline answer was obtained.
OUTCOMES = ("reduced", "repaired", "unmerged", "fallback", "full", "failed")


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of :class:`RemovalNMPC`.

    Attributes
    ----------
    max_repair_rounds:
        Re-solves with added obstacles before falling back to the full NMPC.
    repair_margin:
        [m²] also add removed obstacles with g_{k,j} > −margin at the rejected
        answer (near misses that the next answer is likely to hit).
    merge:
        ``None`` (keep obstacles separate), ``"casadi"`` or ``"torch"``.
    device:
        Device of the ``"torch"`` merge: ``"cpu"``, ``"cuda"`` or ``"auto"``.
    """

    max_repair_rounds: int = 3
    repair_margin: float = 0.1
    merge: str | None = None
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.max_repair_rounds < 0 or self.repair_margin < 0:
            raise ConfigError("PipelineConfig.max_repair_rounds and repair_margin must be >= 0")
        if self.merge not in MERGES:
            raise ConfigError(f"PipelineConfig.merge must be one of {MERGES}, got {self.merge!r}")


@dataclass(frozen=True, eq=False)
class PipelineResult:
    """An answer and how it came about.

    Attributes
    ----------
    solution:
        The returned IPOPT answer (reduced, repaired or full).
    certificate:
        Its check against the full NMPC (all K obstacles).
    outcome:
        One of :data:`OUTCOMES`: ``reduced`` (first reduced answer accepted),
        ``repaired`` (after adding obstacles), ``unmerged`` (the merged NLP
        failed, the unmerged one answered), ``fallback`` (full NMPC after the
        reduced ones failed), ``full`` (the full NMPC was asked for), ``failed``
        (no certified answer; the returned one is IPOPT's last).
    kept:
        Obstacles in the last reduced NLP (K for ``full``/``fallback``).
    predicted:
        Obstacles the predictor kept.
    rounds:
        Repair rounds done.
    iterations:
        IPOPT iterations over every solve made.
    seconds:
        Wall time per phase: ``predict``, ``solve`` (reduced solves),
        ``verify``, ``fallback`` and ``total``.
    """

    solution: NMPCSolution
    certificate: NMPCCertificate
    outcome: str
    kept: int
    predicted: int
    rounds: int
    iterations: int
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """IPOPT converged and the answer is collision-free for all K obstacles."""
        return self.solution.converged and self.certificate.feasible


def solve_full(solver: NMPCSolver, scene: Scene) -> PipelineResult:
    """The full NMPC (all K obstacles), certified like a pipeline answer."""
    start = time.perf_counter()
    solution = solver.solve(scene)
    solved = time.perf_counter()
    certificate = certify_nmpc(solver.problem, scene, solution)
    end = time.perf_counter()
    outcome = "full" if solution.converged and certificate.kkt else "failed"
    seconds = {"predict": 0.0, "solve": solved - start, "verify": end - solved, "fallback": 0.0}
    seconds["total"] = end - start
    k = scene.n_obstacles
    return PipelineResult(solution, certificate, outcome, k, k, 0, solution.iterations, seconds)


class ReachPredictor:
    """Keep the obstacles a feasible trajectory can reach: an exact, non-learned removal."""

    def __init__(self, problem: NMPCProblem) -> None:
        self.problem = problem

    def __call__(self, scene: Scene) -> NDArray[np.bool_]:
        return self.problem.reachable(scene)


class RemovalNMPC:
    """Predict the active obstacles, solve the reduced NMPC, verify, repair or fall back."""

    def __init__(
        self,
        solver: NMPCSolver,
        predictor: Predictor,
        config: PipelineConfig | None = None,
    ) -> None:
        self.solver = solver
        self.predictor = predictor
        self.config = config or PipelineConfig()

    @property
    def problem(self) -> NMPCProblem:
        """The NMPC problem solved."""
        return self.solver.problem

    def solve(self, scene: Scene) -> PipelineResult:
        """One certified answer for ``scene`` (see the module docstring)."""
        self.problem.validate(scene)
        start = time.perf_counter()
        keep = np.asarray(self.predictor(scene), dtype=bool).reshape(-1)
        if keep.shape != (scene.n_obstacles,):
            raise ConfigError(
                f"the predictor returned {keep.size} flags for {scene.n_obstacles} obstacles"
            )
        seconds = {"predict": time.perf_counter() - start, "solve": 0.0, "verify": 0.0}
        predicted, iterations, rounds, merge = int(keep.sum()), 0, 0, self.config.merge
        while rounds <= self.config.max_repair_rounds:
            tick = time.perf_counter()
            solution = self.solver.solve(scene, keep, merge, self.config.device)
            tock = time.perf_counter()
            certificate = certify_nmpc(self.problem, scene, solution)
            seconds["solve"] += tock - tick
            iterations += solution.iterations
            if not solution.converged:
                seconds["verify"] += time.perf_counter() - tock
                if solution.merge is None:
                    break
                merge = None  # the merged NLP is stricter: try the same obstacles unmerged
                continue
            if certificate.feasible and (solution.merge is not None or certificate.kkt):
                seconds["verify"] += time.perf_counter() - tock
                seconds.update(fallback=0.0, total=time.perf_counter() - start)
                outcome = "reduced" if rounds == 0 else "repaired"
                if merge != self.config.merge:
                    outcome = "unmerged"
                return PipelineResult(
                    solution,
                    certificate,
                    outcome,
                    int(keep.sum()),
                    predicted,
                    rounds,
                    iterations,
                    seconds,
                )
            add = violated_obstacles(self.problem, scene, solution.z, self.config.repair_margin)
            add &= ~keep
            seconds["verify"] += time.perf_counter() - tock
            if not add.any():
                break
            keep = keep | add
            rounds += 1
        return self._fallback(scene, predicted, rounds, iterations, seconds, start)

    def _fallback(
        self,
        scene: Scene,
        predicted: int,
        rounds: int,
        iterations: int,
        seconds: dict[str, float],
        start: float,
    ) -> PipelineResult:
        full = solve_full(self.solver, scene)
        seconds["fallback"] = full.seconds["total"]
        seconds["total"] = time.perf_counter() - start
        outcome = "fallback" if full.outcome == "full" else "failed"
        return PipelineResult(
            full.solution,
            full.certificate,
            outcome,
            scene.n_obstacles,
            predicted,
            rounds,
            iterations + full.iterations,
            seconds,
        )
