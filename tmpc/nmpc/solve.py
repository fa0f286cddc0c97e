"""Solve the obstacle NMPC with IPOPT: full, reduced to a kept set, or merged.

>>> solver = NMPCSolver(NMPCProblem())                        # doctest: +SKIP
>>> full = solver.solve(scene)                                 # every obstacle  # doctest: +SKIP
>>> reduced = solver.solve(scene, keep=mask)                   # only mask's     # doctest: +SKIP
>>> merged = solver.solve(scene, keep=mask, merge="torch", device="cuda")  # doctest: +SKIP

:class:`NMPCSolver` caches one NLP per (kind, capacity, device)
(:mod:`tmpc.nmpc.nlp`); reduced solves use the smallest power-of-two capacity
>= the kept count (at least :data:`MIN_CAPACITY`). A solve returns an
:class:`NMPCSolution` whose multipliers are indexed by the *scene's* obstacles
(zero for removed ones), ready for :func:`tmpc.nmpc.verify.certify_nmpc`.
IPOPT's return status is reported, never trusted: verification decides.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import ConfigError, InvalidParameterError
from tmpc.nmpc.nlp import NLP, build_nlp, slot_parameters
from tmpc.nmpc.problem import NX, NMPCProblem, Scene

__all__ = ["MERGES", "MIN_CAPACITY", "NMPCSolution", "NMPCSolver"]

FloatArray = NDArray[np.float64]

#: How kept obstacles enter the NLP: separately, or merged per stage.
MERGES = (None, "casadi", "torch")
#: Smallest slot capacity of a reduced NLP.
MIN_CAPACITY = 4


@dataclass(frozen=True, eq=False)
class NMPCSolution:
    """One IPOPT answer, in the indexing of the scene it was asked for.

    Attributes
    ----------
    z:
        ``(6N,)`` decision vector (states x_1..x_N then inputs).
    objective:
        NMPC cost at ``z``.
    status:
        IPOPT's return status (e.g. ``"Solve_Succeeded"``).
    converged:
        IPOPT's success flag (not a certificate).
    iterations:
        IPOPT iterations (of both runs when restarted).
    seconds:
        Wall time of the solver call (``perf_counter``), NLP cached.
    kept:
        Indices of the scene's obstacles the NLP contained.
    merge:
        ``None``, ``"casadi"`` or ``"torch"``.
    lam_dyn:
        ``(4N,)`` multipliers of the dynamics rows (CasADi sign convention:
        ∇f + J_gᵀλ_g + λ_x = 0).
    mu:
        ``(N, K)`` obstacle multipliers >= 0 of all scene obstacles; removed ones
        are 0; for a merged solve μ_{kj} = ν_k w_{kj} (softmax weights).
    nu:
        ``(N,)`` multipliers of the merged rows (``None`` unless merged).
    lam_x:
        ``(6N,)`` bound multipliers (> 0 at an upper, < 0 at a lower bound).
    restarted:
        IPOPT failed from the zero-input rollout and was run again from the
        braking rollout (``NMPCConfig.restart``).
    """

    z: FloatArray
    objective: float
    status: str
    converged: bool
    iterations: int
    seconds: float
    kept: NDArray[np.int64]
    merge: str | None
    lam_dyn: FloatArray
    mu: FloatArray
    nu: FloatArray | None
    lam_x: FloatArray
    restarted: bool = False


class NMPCSolver:
    """IPOPT on the NLPs of one :class:`NMPCProblem`, built once and cached."""

    def __init__(self, problem: NMPCProblem | None = None) -> None:
        self.problem = problem or NMPCProblem()
        self._nlps: dict[tuple[str, int, str], NLP] = {}

    def nlp(self, kind: str, capacity: int = 0, device: str = "cpu") -> NLP:
        """The cached NLP of this kind, capacity and (for ``lse-torch``) device."""
        key = (kind, capacity, device if kind == "lse-torch" else "")
        if key not in self._nlps:
            self._nlps[key] = build_nlp(self.problem, kind, capacity, device)
        return self._nlps[key]

    @staticmethod
    def capacity(kept: int) -> int:
        """Slots of a reduced NLP holding ``kept`` obstacles: a power of two >= MIN_CAPACITY."""
        return max(MIN_CAPACITY, 1 << max(int(kept) - 1, 0).bit_length())

    def solve(
        self,
        scene: Scene,
        keep: ArrayLike | None = None,
        merge: str | None = None,
        device: str = "cpu",
        warm_start: NMPCSolution | None = None,
    ) -> NMPCSolution:
        """Solve with the obstacles ``keep`` (boolean mask over the scene; all when ``None``).

        ``merge`` merges the kept obstacles per stage (``"casadi"``: symbolic,
        ``"torch"``: the batched evaluator on ``device``). ``warm_start``, a
        previous solution of the same scene, gives IPOPT its primal point and
        multipliers (mapped to this obstacle set; new obstacles start at 0).
        """
        if merge not in MERGES:
            raise ConfigError(f"merge must be one of {MERGES}, got {merge!r}")
        self.problem.validate(scene)
        kept = self._kept(scene, keep)
        sub = scene.subset(kept)
        if sub.n_obstacles == 0:
            merge = None
        nlp = self._select(sub.n_obstacles, merge, device, full=keep is None)
        if nlp.kind == "lse-torch":
            assert nlp.evaluator is not None
            nlp.evaluator.set_obstacles(sub.centres, self.problem.inflated_radii(sub))
            p = np.concatenate([scene.initial_state, scene.goal])
        else:
            p = slot_parameters(self.problem, sub, nlp.capacity)
        lbx, ubx = self.problem.bounds()
        lbg, ubg = nlp.constraint_bounds(self.problem.config.horizon)
        args = {"p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        function = nlp.cold
        if warm_start is None:
            args["x0"] = self.problem.initial_guess(scene)
        else:
            args.update(self._warm_arguments(warm_start, nlp, kept))
            function = nlp.warm
        start = time.perf_counter()
        raw = function(**args)
        stats = dict(function.stats())
        if not stats.get("success", False) and warm_start is None and self.problem.config.restart:
            iterations = int(stats.get("iter_count", 0))
            args["x0"] = self.problem.braking_guess(scene)
            raw = function(**args)
            stats = dict(function.stats())
            stats["iter_count"] = iterations + int(stats.get("iter_count", 0))
            stats["restarted"] = True
        seconds = time.perf_counter() - start
        return self._solution(scene, nlp, kept, merge, raw, stats, seconds)

    def _kept(self, scene: Scene, keep: ArrayLike | None) -> NDArray[np.int64]:
        k = scene.n_obstacles
        if keep is None:
            return np.arange(k)
        mask = np.asarray(keep)
        if mask.dtype != np.bool_ or mask.shape != (k,):
            raise InvalidParameterError(
                f"keep must be a boolean mask over the scene's {k} obstacles, got dtype "
                f"{mask.dtype} and shape {mask.shape}"
            )
        return np.flatnonzero(mask).astype(np.int64)

    def _select(self, m: int, merge: str | None, device: str, full: bool) -> NLP:
        if m == 0:
            return self.nlp("plain", 0)
        if merge == "torch":
            return self.nlp("lse-torch", 0, device)
        capacity = m if full else self.capacity(m)
        return self.nlp("lse" if merge == "casadi" else "plain", capacity)

    def _warm_arguments(self, warm: NMPCSolution, nlp: NLP, kept: NDArray[np.int64]) -> dict:
        n = self.problem.config.horizon
        if warm.mu.shape[1] < (kept.max() + 1 if kept.size else 0):
            raise InvalidParameterError("warm_start belongs to a scene with fewer obstacles")
        mu = warm.mu[:, kept]
        if nlp.kind == "plain":
            obstacle = np.zeros((n, nlp.capacity))
            obstacle[:, : kept.size] = mu
            lam_obstacle = obstacle.ravel()
        else:
            lam_obstacle = warm.nu if warm.nu is not None else mu.sum(axis=1)
        lam_g = np.concatenate([warm.lam_dyn, lam_obstacle[: nlp.n_obstacle_rows]])
        return {"x0": warm.z, "lam_x0": warm.lam_x, "lam_g0": lam_g}

    def _solution(
        self,
        scene: Scene,
        nlp: NLP,
        kept: NDArray[np.int64],
        merge: str | None,
        raw: dict,
        stats: dict,
        seconds: float,
    ) -> NMPCSolution:
        n = self.problem.config.horizon
        z = np.asarray(raw["x"], dtype=float).ravel()
        lam_g = np.asarray(raw["lam_g"], dtype=float).ravel()
        mu = np.zeros((n, scene.n_obstacles))
        nu = None
        rows = lam_g[NX * n :]
        if nlp.kind == "plain" and kept.size:
            mu[:, kept] = rows.reshape(n, nlp.capacity)[:, : kept.size]
        elif kept.size:
            nu = rows.copy()
            mu[:, kept] = nu[:, None] * self._merge_weights(scene.subset(kept), z)
        return NMPCSolution(
            z=z,
            objective=float(raw["f"]),
            status=str(stats.get("return_status", "unknown")),
            converged=bool(stats.get("success", False)),
            iterations=int(stats.get("iter_count", -1)),
            seconds=seconds,
            kept=kept,
            merge=merge,
            lam_dyn=lam_g[: NX * n].copy(),
            mu=mu,
            nu=nu,
            lam_x=np.asarray(raw["lam_x"], dtype=float).ravel(),
            restarted=bool(stats.get("restarted", False)),
        )

    def _merge_weights(self, sub: Scene, z: FloatArray) -> FloatArray:
        """``(N, m)`` softmax weights of the merged rows at ``z`` (NumPy)."""
        g = self.problem.obstacle_values(z, sub) * self.problem.config.beta
        g -= g.max(axis=1, keepdims=True)
        w = np.exp(g)
        return np.asarray(w / w.sum(axis=1, keepdims=True))
