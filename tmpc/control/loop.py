r"""The TransformerMPC execution loop: predict → reduce → solve → verify → repair → full.

For one parameter θ of a :class:`~tmpc.qp.parametric.ParametricQP`:

1. **Predict** (:class:`~tmpc.learn.predictor.Predictor`): a probability
   :math:`p_i` that row *i* is active, and a warm start :math:`\hat z`.
2. **Reduce**: keep the rows with :math:`p_i \ge` the predictor's threshold
   (chosen on validation data for coverage). The reduced QP keeps them as
   *inequalities*: it is a relaxation of the full QP, and by the paper's
   Lemma 1 it has the same optimum whenever the kept rows cover the optimal
   active set.
3. **Solve** the reduced QP with the chosen backend, passing :math:`\hat z`
   to backends that consume a primal start and the rows with
   :math:`p_i \ge 0.5` as the initial working set to DAQP and qpOASES.
4. **Verify** against *every* original row. The check is a certificate, not a
   heuristic: with the reduced duals extended by zeros on the removed rows,
   :func:`~tmpc.qp.certificate.certify` checks primal feasibility, stationarity, dual
   sign, complementarity and the duality gap of the **original** QP. A
   relaxation's optimum that is feasible for the original problem is its
   optimum, so the certificate holds exactly when the reduction was harmless.
5. **Repair**: rows the reduced solution violates are added back and the
   reduced QP re-solved, warm-started, for a bounded number of rounds.
6. **Full**: otherwise the full QP is solved. Every returned answer carries a
   certificate of the original QP; if even the full solve cannot be
   certified, :class:`~tmpc.errors.SolverFailedError` is raised — an
   uncertified answer is never returned.

Answers of interior-point and ADMM backends are ε-optimal; they are polished
into the exact solution on their active set (a KKT solve) when that certifies
too (``PipelineConfig.polish``), so that every backend returns the same z*.

The analytic variant (paper Section III-D) replaces step 3 by the KKT solve of
the predicted active rows as equalities (:mod:`tmpc.qp.analytic`), accepted only
when the certificate of step 4 holds (all rows feasible, multipliers
non-negative); otherwise it continues with steps 3, 5 and 6. For an active set
whose solution map is cached, answer, ``q(θ)``, ``h(θ)`` and the certificate's
residuals come from one compiled call (:meth:`tmpc.qp.analytic.AnalyticSolver.certified`),
without building the QP first; the same residuals as :func:`~tmpc.qp.certificate.certify`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.control.types import (
    ACTIVE_SET_SOLVERS,
    LOOSE_ACTIVE,
    PATHS,
    WORKING_SET_THRESHOLD,
    Answer,
    PipelineConfig,
    Result,
    Timing,
)
from tmpc.errors import ConfigError, SolverFailedError
from tmpc.learn.predictor import Predictor
from tmpc.qp.certificate import PROFILES, Certificate, Tolerances, certify
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.polish import CholeskyKKT, polish_working_set
from tmpc.qp.program import QP
from tmpc.qp.solution import Solution, WarmStart
from tmpc.solvers import get_adapter
from tmpc.solvers import solve as solve_qp

__all__ = ["PATHS", "PipelineConfig", "Result", "Timing", "TransformerMPC"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


#: Backends whose persistent-workspace answers are exact vertices (no polishing needed).
EXACT_HOT = frozenset({"daqp"})


class TransformerMPC:
    """Predict → reduce → solve → verify → repair → full, certified (see the module docstring).

    Parameters
    ----------
    qp:
        The robot's parametric QP.
    predictor:
        Active-row probabilities and warm start from θ.
    solver:
        Backend name (shortcut for ``PipelineConfig(solver=...)``).
    config:
        Further settings; ``solver`` overrides ``config.solver`` when both are given.
    robot:
        The robot the QP belongs to, when known (set by :meth:`load`).
    """

    def __init__(
        self,
        qp: ParametricQP,
        predictor: Predictor,
        solver: str | None = None,
        config: PipelineConfig | None = None,
        robot: Any = None,
    ) -> None:
        config = config or PipelineConfig()
        if solver is not None and solver != config.solver:
            config = PipelineConfig(**{**config.__dict__, "solver": solver})
        if predictor.n_rows != qp.m or predictor.n_params != qp.n_params:
            raise ConfigError(
                f"predictor {predictor.name!r} expects θ of size {predictor.n_params} and "
                f"{predictor.n_rows} rows, but the QP {qp.name!r} has θ of size "
                f"{qp.n_params} and {qp.m} rows: it was trained for another robot or config"
            )
        self.qp = qp
        self.robot = robot
        self.predictor = predictor
        self.config = config
        self.adapter = get_adapter(config.solver)
        self.tolerances: Tolerances = PROFILES[config.tolerances]
        self._settings = {**self.adapter.default_settings, **config.settings}
        self._kkt = CholeskyKKT.maybe(qp.P) if config.polish else None
        self._hot = None
        if config.hot_fallback:
            sequence = getattr(self.adapter, "sequence", None)
            if sequence is None:
                raise ConfigError(
                    f"hot_fallback needs a backend with a persistent workspace (daqp, qpoases); "
                    f"{config.solver} has none: use hot_fallback=False"
                )
            self._hot = sequence(self._settings)
        self._analytic = None
        if config.analytic:
            from tmpc.qp.analytic import AnalyticSolver

            self._analytic = AnalyticSolver(qp, cache_size=config.kkt_cache_size)

    @classmethod
    def load(cls, model_dir: Path | str, solver: str = "daqp", **config: Any) -> TransformerMPC:
        """A pipeline for the robot and predictors trained in ``model_dir``.

        ``model_dir`` is a ``tmpc train --out`` folder (holding the
        ``transformer`` and, if trained, ``warmstart`` checkpoints); the robot
        is rebuilt from the checkpoint's robot name and config. Π^w is loaded
        only for backends that consume a primal warm start.
        """
        from tmpc.learn.deploy import load_pipeline_parts

        # Π^w's forward pass is skipped for backends that would ignore its warm start.
        warm_start = get_adapter(solver).uses_primal_start and config.get("use_warm_start", True)
        robot, predictor = load_pipeline_parts(model_dir, warm_start=warm_start)
        return cls(robot.qp, predictor, config=PipelineConfig(solver=solver, **config), robot=robot)

    @property
    def settings(self) -> dict[str, Any]:
        """Backend settings in use (the adapter's defaults updated by the config)."""
        return self._settings

    # -- the loop ---------------------------------------------------------------------------

    def solve(self, theta: ArrayLike) -> Result:
        """The certified optimum of the original QP at θ (see the module docstring)."""
        timing = Timing()
        start = time.perf_counter()
        probabilities, warm_x = self.predictor.predict(theta)
        predicted = probabilities >= self.predictor.threshold
        timing.inference = time.perf_counter() - start

        qp = None
        if self._analytic is not None:
            result, qp = self._try_cached_analytic(theta, probabilities, predicted, timing)
            if result is not None:
                return result
        if qp is None:
            start = time.perf_counter()
            qp = self.qp.instantiate(theta)
            timing.build = time.perf_counter() - start
            if self._analytic is not None:
                result = self._try_analytic(theta, qp, probabilities, predicted, timing)
                if result is not None:
                    return result
        if self._hot is not None:
            return self._solve_hot(qp, probabilities, predicted, warm_x, timing)
        return self._solve_reduced(qp, probabilities, predicted, warm_x, timing)

    def _solve_hot(
        self,
        qp: QP,
        probabilities: FloatArray,
        predicted: BoolArray,
        warm_x: FloatArray | None,
        timing: Timing,
    ) -> Result:
        """The full QP through the persistent workspace (``hot_fallback``), certified."""
        assert self._hot is not None
        start = time.perf_counter()
        solution = self._hot.solve(qp, WarmStart(active=probabilities >= WORKING_SET_THRESHOLD))
        answer = None
        if solution.optimal and solution.x is not None and solution.y is not None:
            certificate = certify(qp, solution.x, solution.y, self.tolerances, y_eq=solution.y_eq)
            if certificate.optimal:
                answer = (solution.x, solution.y, solution.y_eq, certificate)
        timing.full = time.perf_counter() - start
        if answer is not None and self.config.polish and self.config.solver not in EXACT_HOT:
            # qpOASES' hot start can end at its regularised Hessian's optimum (|Δz| ~ 1e-4
            # on Atlas, yet certified): polish to the exact KKT point, kept if it certifies.
            answer = self._polish(qp, *answer, timing)
        if answer is None:  # the cold full solve decides (and raises if it cannot certify)
            hot_time = timing.full
            result = self._solve_full(qp, predicted, warm_x, 0, 0, timing, 0.0)
            timing.full += hot_time
            return result
        x, y, y_eq, certificate = answer
        return Result(
            x=x,
            y=y,
            y_eq=y_eq,
            path="full",
            kept=np.ones(qp.m, dtype=bool),
            predicted=predicted,
            rounds=0,
            iterations=max(solution.iterations, 0),
            timing=timing,
            certificate=certificate,
            reduced_solve_time=0.0,
        )

    def solve_full(self, theta: ArrayLike) -> Solution:
        """The plain full solve with the configured backend (certified), for comparison."""
        return solve_qp(
            self.qp.instantiate(theta),
            self.config.solver,
            settings=self.config.settings,
            tolerances=self.tolerances,
        )

    def _solve_reduced(
        self,
        qp: QP,
        probabilities: FloatArray,
        predicted: BoolArray,
        warm_x: FloatArray | None,
        timing: Timing,
    ) -> Result:
        start = time.perf_counter()
        kept = predicted.copy()
        likely = probabilities >= WORKING_SET_THRESHOLD
        solution = self._solve_rows(qp, kept, likely, warm_x)
        timing.solve += time.perf_counter() - start
        reduced_time = solution.total_time
        iterations = max(solution.iterations, 0)

        start = time.perf_counter()
        answer, violated = self._verify(qp, kept, solution)
        timing.verify += time.perf_counter() - start
        rounds = 0
        start = time.perf_counter()
        while answer is None and violated is not None and rounds < self.config.max_repair_rounds:
            rounds += 1
            assert solution.x is not None
            kept |= violated
            guess = violated | (certificate_active(qp, solution.x, self.tolerances) & kept)
            solution = self._solve_rows(qp, kept, guess, solution.x)
            iterations += max(solution.iterations, 0)
            answer, violated = self._verify(qp, kept, solution)
        timing.repair = time.perf_counter() - start
        if (
            answer is None
            and violated is None
            and solution.x is not None
            and solution.y is not None
        ):
            answer = self._rescued(qp, solution.x, _expand(solution.y, kept, qp.m), timing)
        elif answer is not None:
            answer = self._polished(qp, *answer, timing)
        if answer is None:
            return self._solve_full(qp, predicted, warm_x, rounds, iterations, timing, reduced_time)
        x, y, y_eq, certificate = answer
        return Result(
            x=x,
            y=y,
            y_eq=y_eq,
            path="reduced" if rounds == 0 else "repaired",
            kept=kept,
            predicted=predicted,
            rounds=rounds,
            iterations=iterations,
            timing=timing,
            certificate=certificate,
            reduced_solve_time=reduced_time,
        )

    def _solve_rows(
        self, qp: QP, kept: BoolArray, likely: BoolArray, warm_x: FloatArray | None
    ) -> Solution:
        reduced = qp.select_rows(kept)
        warm = None
        adapter = self.adapter
        use_x = self.config.use_warm_start and adapter.uses_primal_start and warm_x is not None
        use_set = self.config.use_working_set and adapter.uses_working_set
        if use_x or use_set:
            warm = WarmStart(
                x=warm_x if use_x else None,
                active=likely[kept] if use_set else None,
            )
        return adapter.solve(reduced, warm, self._settings)

    def _verify(
        self, qp: QP, kept: BoolArray, solution: Solution
    ) -> tuple[Answer | None, BoolArray | None]:
        """``(answer, None)`` when certified for the original QP, else ``(None, violated rows)``.

        ``violated`` is ``None`` when repair cannot help: no answer, or a
        feasible answer that does not certify (an inexact backend: the caller
        may still polish it).
        """
        if solution.status != "optimal" or solution.x is None or solution.y is None:
            return None, None
        y = _expand(solution.y, kept, qp.m)
        try:
            certificate = certify(qp, solution.x, y, self.tolerances, y_eq=solution.y_eq)
        except ValueError:  # NaN in a backend's answer
            return None, None
        if certificate.optimal:
            return (solution.x, y, solution.y_eq, certificate), None
        violated = certificate.slack < -certificate.bounds["primal"]
        if violated.any() and not (violated & kept).any():
            return None, violated
        return None, None

    def _solve_full(
        self,
        qp: QP,
        predicted: BoolArray,
        warm_x: FloatArray | None,
        rounds: int,
        iterations: int,
        timing: Timing,
        reduced_time: float,
    ) -> Result:
        start = time.perf_counter()
        warm = None
        if self.config.use_warm_start and self.adapter.uses_primal_start and warm_x is not None:
            warm = WarmStart(x=warm_x)
        solution = solve_qp(
            qp,
            self.config.solver,
            warm,
            self.config.settings,
            tolerances=self.tolerances,
            check=False,
        )
        if not solution.optimal and warm is not None:  # a bad warm start must not cost the answer
            solution = solve_qp(
                qp,
                self.config.solver,
                None,
                self.config.settings,
                tolerances=self.tolerances,
                check=False,
            )
        timing.full = time.perf_counter() - start
        answer = self._full_answer(qp, solution, timing)
        if answer is None:
            raise SolverFailedError(
                f"{self.config.solver} could not certify the full QP either (status "
                f"{solution.status!r}, {solution.raw_status!r}); no answer is returned. Try "
                "another solver or a looser tolerance profile."
            )
        x, y, y_eq, certificate = answer
        return Result(
            x=x,
            y=y,
            y_eq=y_eq,
            path="full",
            kept=np.ones(qp.m, dtype=bool),
            predicted=predicted,
            rounds=rounds,
            iterations=iterations + max(solution.iterations, 0),
            timing=timing,
            certificate=certificate,
            reduced_solve_time=reduced_time,
        )

    def _full_answer(self, qp: QP, solution: Solution, timing: Timing) -> Answer | None:
        """The full solve's answer, polished; an uncertified one only if polishing certifies it."""
        if solution.x is None or solution.y is None:
            return None
        if solution.optimal and solution.certificate is not None:
            return self._polished(
                qp, solution.x, solution.y, solution.y_eq, solution.certificate, timing
            )
        return self._rescued(qp, solution.x, solution.y, timing)

    def _rescued(self, qp: QP, x: FloatArray, y: FloatArray, timing: Timing) -> Answer | None:
        """A narrowly uncertified answer polished on its (loosely detected) active set."""
        if not self.config.polish:
            return None
        start = time.perf_counter()
        slack = qp.h - qp.G @ x
        working = (slack <= LOOSE_ACTIVE * (1.0 + np.abs(qp.h))) | (y > self.tolerances.strong)
        polished = polish_working_set(qp, working, self.tolerances, kkt=self._kkt)
        timing.polish += time.perf_counter() - start
        return polished

    def _polished(
        self,
        qp: QP,
        x: FloatArray,
        y: FloatArray,
        y_eq: FloatArray | None,
        certificate: Certificate,
        timing: Timing,
    ) -> Answer:
        """The exact KKT point on the answer's active set, when polishing applies and certifies."""
        if not self.config.polish or self.config.solver in ACTIVE_SET_SOLVERS:
            return x, y, y_eq, certificate
        return self._polish(qp, x, y, y_eq, certificate, timing)

    def _polish(
        self,
        qp: QP,
        x: FloatArray,
        y: FloatArray,
        y_eq: FloatArray | None,
        certificate: Certificate,
        timing: Timing,
    ) -> Answer:
        """The exact KKT point on the answer's active set if it certifies, else the answer."""
        start = time.perf_counter()
        working = certificate.active | (y > self.tolerances.strong)
        polished = polish_working_set(qp, working, self.tolerances, kkt=self._kkt)
        timing.polish += time.perf_counter() - start
        return polished if polished is not None else (x, y, y_eq, certificate)

    @property
    def hot_workspace(self) -> Any:
        """The backend's persistent workspace of ``hot_fallback`` (``None`` without it)."""
        return self._hot

    def warm_analytic(self, active_sets: Any) -> int:
        """Precompute the analytic path's solution maps for ``active_sets`` (see
        :meth:`tmpc.qp.analytic.AnalyticSolver.warm`); returns how many were built."""
        if self._analytic is None:
            raise ConfigError("warm_analytic needs a pipeline built with analytic=True")
        return self._analytic.warm(active_sets)

    def _try_cached_analytic(
        self, theta: ArrayLike, probabilities: FloatArray, predicted: BoolArray, timing: Timing
    ) -> tuple[Result | None, QP | None]:
        """The analytic path for a cached set in one compiled call (build and check included).

        Returns ``(result, None)`` when certified, ``(None, qp)`` when the set
        was wrong (``qp``, the QP at θ, is reused by the reduced solve), and
        ``(None, None)`` when the fused call does not apply.
        """
        assert self._analytic is not None
        start = time.perf_counter()
        active = probabilities >= WORKING_SET_THRESHOLD
        theta = np.asarray(theta, dtype=float)  # the kernel rejects NaN/inf entries itself
        if theta.shape != (self.qp.n_params,):
            return None, None  # instantiate explains the shape error
        fused = self._analytic.certified(theta, active, self.tolerances)
        timing.solve = time.perf_counter() - start
        if fused is None:
            return None, None
        x, y, q, h, certificate = fused
        if not certificate.optimal:
            return None, QP.trusted(self.qp.P, q, self.qp.G, h, None, None, self.qp.rows)
        return _analytic_result(x, y, None, certificate, active, predicted, timing), None

    def _try_analytic(
        self,
        theta: ArrayLike,
        qp: QP,
        probabilities: FloatArray,
        predicted: BoolArray,
        timing: Timing,
    ) -> Result | None:
        assert self._analytic is not None
        start = time.perf_counter()
        active = probabilities >= WORKING_SET_THRESHOLD
        candidate = self._analytic.solve(theta, active, qp)
        timing.solve = time.perf_counter() - start
        if candidate is None:
            return None
        start = time.perf_counter()
        x, y, y_eq = candidate
        certificate = certify(qp, x, y, self.tolerances, y_eq=y_eq)
        timing.verify = time.perf_counter() - start
        if not certificate.optimal:
            return None
        return _analytic_result(x, y, y_eq, certificate, active, predicted, timing)


def _analytic_result(
    x: FloatArray,
    y: FloatArray,
    y_eq: FloatArray | None,
    certificate: Certificate,
    active: BoolArray,
    predicted: BoolArray,
    timing: Timing,
) -> Result:
    """The :class:`Result` of an accepted analytic answer (no solver iterations)."""
    return Result(
        x=x,
        y=y,
        y_eq=y_eq,
        path="analytic",
        kept=active,
        predicted=predicted,
        rounds=0,
        iterations=0,
        timing=timing,
        certificate=certificate,
        reduced_solve_time=timing.solve,
    )


def certificate_active(qp: QP, x: FloatArray, tolerances: Tolerances) -> BoolArray:
    """Rows of ``qp`` that hold with equality (within tolerance) at ``x``."""
    return qp.h - qp.G @ x <= tolerances.active


def _expand(values: FloatArray | None, kept: BoolArray, m: int) -> FloatArray:
    full = np.zeros(m)
    if values is not None:
        full[kept] = values
    return full
