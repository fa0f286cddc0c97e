r"""The TransformerMPC execution loop: predict → reduce → solve → verify → repair → full.

For one parameter θ of a :class:`~tmpc.qp.parametric.ParametricQP`,
:meth:`TransformerMPC.solve` calls one named step after the other:

1. **Predict** (``_predict``, a :class:`~tmpc.learn.predictor.Predictor`): a
   probability :math:`p_i` that row *i* is active, and a warm start :math:`\hat z`.
2. **Reduce**: keep the rows with :math:`p_i \ge` the predictor's threshold
   (chosen on validation data for coverage). The reduced QP keeps them as
   *inequalities*: it is a relaxation of the full QP, and by the paper's
   Lemma 1 it has the same optimum whenever the kept rows cover the optimal
   active set.
3. **Solve** the reduced QP with the chosen backend
   (:meth:`~tmpc.control.reduced.ReducedPath.solve`), passing :math:`\hat z` to
   the backends that consume a primal start (``adapter.uses_primal_start``) and
   the rows with :math:`p_i \ge 0.5` as the initial working set to those that
   use one (``adapter.uses_working_set``: DAQP, qpOASES and HiGHS).
4. **Verify** against *every* original row (:meth:`~tmpc.control.reduced.ReducedPath.verify`).
   The check is a certificate, not a heuristic: with the reduced duals extended
   by zeros on the removed rows, :func:`~tmpc.qp.certificate.certify` checks
   primal feasibility, stationarity, dual sign, complementarity and the duality
   gap of the **original** QP. A relaxation's optimum that is feasible for the
   original problem is its optimum, so the certificate holds exactly when the
   reduction was harmless.
5. **Repair** (:meth:`~tmpc.control.reduced.ReducedPath.repair`): when the only
   rows the reduced solution violates are removed ones, they are added back and
   the reduced QP re-solved, started from the previous answer, for at most
   ``max_repair_rounds`` rounds.
6. **Full** (``_solve_full``): otherwise the full QP is solved. An infeasible
   or unbounded QP raises :class:`~tmpc.errors.InfeasibleProblemError` or
   :class:`~tmpc.errors.UnboundedProblemError`; a backend that fails on a
   feasible QP hands it to the exact path.
7. **Exact** (:mod:`tmpc.control.exactness`): every answer is checked to be a
   vertex holding at the ``exact`` profile; one that is not is replaced by the
   vertex behind it, or DAQP solves the whole QP (``path == "exact"``). An
   uncertified or ε-optimal answer is never returned.

Answers of backends that are not exact active-set methods (``adapter.exact_vertex``
false: interior-point, ADMM and proximal methods, HiGHS) are ε-optimal; they are
polished into the exact solution on their active set (a KKT solve) when that
certifies too (``PipelineConfig.polish``), so that every backend returns the
same z*; answers that narrowly fail are polished on their loosely detected
active set (:mod:`tmpc.control.polishing`).

The analytic variant (paper Section III-D, ``_analytic_path``) replaces steps 2–5
by the KKT solve of the rows with :math:`p_i \ge 0.5` as equalities, for *any*
predicted set (:mod:`tmpc.qp.analytic`): the compiled range-space kernel
(:mod:`tmpc.qp.range_space`) solves it, certifies the answer against every row
of the QP at θ at the ``exact`` profile and, for a wrong guess, does up to
``max_repair_rounds`` repair rounds (negative multipliers leave, violated rows
join), all in one call that never builds the QP. An accepted answer is a vertex
whose certificate holds at the loop's profile and at ``exact`` (step 7 keeps it
as it is); when the kernel fails (a negative code) the QP at θ is built and the
loop continues with steps 3, 5 and 6 (or the hot full solve). QPs the kernel
does not take (equality rows, a semidefinite ``P``) get a direct KKT solve of
the set on the built QP, certified like step 4.

With ``hot_fallback`` (backends with ``adapter.persistent_workspace``: DAQP,
qpOASES), steps 2–5 are replaced by the full QP in the backend's persistent
workspace (``_solve_hot``), started from the rows with :math:`p_i \ge 0.5`; its
answer is polished unless the workspace's answers are exact
(``adapter.exact_hot``: DAQP), and one that does not certify goes to step 6.

In a control loop (:mod:`tmpc.control.plant_commands`): ``command(θ)`` is the input to
apply, ``controller(θ)`` the ``z*`` that ``robot.simulate`` takes; ``last_result()``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tmpc.control.exactness import ExactGate
from tmpc.control.plant_commands import PlantCommands
from tmpc.control.polishing import Polisher
from tmpc.control.reduced import ReducedPath, primal_start
from tmpc.control.types import (
    PATHS,
    Answer,
    Attempt,
    PipelineConfig,
    Prediction,
    Result,
    Timing,
)
from tmpc.errors import ConfigError
from tmpc.learn.predictor import Predictor
from tmpc.qp.certificate import PROFILES, Tolerances, certify
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.polish import CholeskyKKT
from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_INFEASIBLE, STATUS_UNBOUNDED, Solution, WarmStart
from tmpc.solvers import get_adapter, raise_for_status
from tmpc.solvers import solve as solve_qp
from tmpc.solvers.base import Workspace

__all__ = ["PATHS", "PipelineConfig", "Result", "Timing", "TransformerMPC"]


class TransformerMPC(PlantCommands):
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
        kkt = CholeskyKKT.maybe(qp.P) if config.polish else None
        self._polisher = Polisher(config.polish, self.adapter.exact_vertex, self.tolerances, kkt)
        self._gate = ExactGate(
            self.adapter.exact_vertex, self.tolerances, kkt or CholeskyKKT.maybe(qp.P)
        )
        self._reduced = ReducedPath(
            self.adapter, config, self._settings, self.tolerances, self._polisher
        )
        self._hot: Workspace | None = None
        if config.hot_fallback:
            if not self.adapter.persistent_workspace:
                raise ConfigError(
                    f"hot_fallback needs a backend with a persistent workspace (daqp, qpoases); "
                    f"{config.solver} has none: use hot_fallback=False"
                )
            self._hot = self.adapter.sequence(self._settings)
        self._last: Result | None = None
        self._analytic = None
        if config.analytic:
            from tmpc.qp.analytic import AnalyticSolver

            self._analytic = AnalyticSolver(qp, max_rounds=config.max_repair_rounds)

    @classmethod
    def load(cls, model_dir: Path | str, solver: str = "daqp", **config: Any) -> TransformerMPC:
        """A pipeline for the robot and predictors trained in ``model_dir``.

        ``model_dir`` is a ``tmpc train --out`` folder (holding the
        ``transformer`` and, if trained, ``warmstart`` checkpoints); the robot
        is rebuilt from the checkpoint's robot name and config. Π^w is loaded
        only for backends that consume a primal warm start.
        """
        from tmpc.config import from_dict
        from tmpc.learn.deploy import load_pipeline_parts

        # unknown or mistyped fields: a ConfigError naming them, before any file is read
        settings = from_dict(PipelineConfig, {"solver": solver, **config}, where="TransformerMPC")
        # Π^w's forward pass is skipped for backends that would ignore its warm start.
        warm_start = get_adapter(solver).uses_primal_start and settings.use_warm_start
        robot, predictor = load_pipeline_parts(model_dir, warm_start=warm_start)
        return cls(robot.qp, predictor, config=settings, robot=robot)

    @property
    def settings(self) -> dict[str, Any]:
        """Backend settings in use (the adapter's defaults updated by the config)."""
        return self._settings

    @property
    def hot_workspace(self) -> Any:
        """The backend's persistent workspace of ``hot_fallback`` (``None`` without it)."""
        return self._hot

    def solve_full(self, theta: ArrayLike) -> Solution:
        """The plain full solve with the configured backend (certified), for comparison."""
        return solve_qp(
            self.qp.instantiate(theta),
            self.config.solver,
            settings=self.config.settings,
            tolerances=self.tolerances,
        )

    def _solved(self, theta: ArrayLike) -> np.ndarray:
        self._last = self.solve(theta)
        return self._last.x

    def last_result(self) -> Result:
        """The :class:`Result` of the last ``command(θ)`` or ``controller(θ)`` call."""
        if self._last is None:
            raise ConfigError("no step has been answered yet: call command(θ) first")
        return self._last

    def reset(self) -> None:
        """A new episode: the loop keeps no working set between solves (only the hot
        backend's workspace, which any θ may use); the last result is forgotten."""
        self._last = None

    # -- the loop ---------------------------------------------------------------------------

    def solve(self, theta: ArrayLike) -> Result:
        """The certified optimum of the original QP at θ (see the module docstring)."""
        timing = Timing()
        prediction = self._predict(theta, timing)  # 1. predict
        analytic = self._analytic_path(theta, prediction, timing)  # III-D (analytic=True)
        if isinstance(analytic, Attempt):
            return _result(analytic, prediction, timing)
        qp = analytic if analytic is not None else self._build(theta, timing)
        if self._hot is not None:  # hot_fallback: the full QP in the persistent workspace
            attempt = self._solve_hot(qp, prediction, timing)
        else:
            attempt = self._reduced.solve(qp, prediction, timing)  # 2.-4. reduce, solve, verify
            attempt = self._reduced.repair(qp, attempt, timing)  # 5. repair
            attempt = self._reduced.finish(qp, attempt, timing)  # polish, or rescue
        if attempt.answer is None:
            attempt = self._solve_full(qp, prediction, attempt, timing)  # 6. full, or raise
        attempt = self._gate.check(qp, attempt, timing)  # exact, or the exact path
        return _result(attempt, prediction, timing)

    def _predict(self, theta: ArrayLike, timing: Timing) -> Prediction:
        """Step 1: Π^c's row probabilities (thresholded: the kept rows) and Π^w's warm start."""
        start = time.perf_counter()
        probabilities, warm_x = self.predictor.predict(theta)
        predicted = probabilities >= self.predictor.threshold
        timing.inference = time.perf_counter() - start
        return Prediction(probabilities, predicted, warm_x)

    def _build(self, theta: ArrayLike, timing: Timing) -> QP:
        """The original QP at θ."""
        start = time.perf_counter()
        qp = self.qp.instantiate(theta)
        timing.build = time.perf_counter() - start
        return qp

    def _solve_hot(self, qp: QP, prediction: Prediction, timing: Timing) -> Attempt:
        """The full QP through the persistent workspace (``hot_fallback``), certified.

        Without a certified answer the attempt has none, and the cold full solve decides.
        """
        assert self._hot is not None
        start = time.perf_counter()
        solution = self._hot.solve(qp, WarmStart(active=prediction.likely))
        answer = None
        if solution.optimal and solution.x is not None and solution.y is not None:
            certificate = certify(qp, solution.x, solution.y, self.tolerances, y_eq=solution.y_eq)
            if certificate.optimal:
                answer = Answer(solution.x, solution.y, solution.y_eq, certificate)
        timing.full += time.perf_counter() - start
        if answer is not None and not self.adapter.exact_hot:
            # qpOASES' hot start can end at its regularised Hessian's optimum (|Δz| ~ 1e-4
            # on Atlas, yet certified): polish to the exact KKT point, kept if it certifies.
            answer = self._polisher.polish(qp, answer, timing)
        everything = np.ones(qp.m, dtype=bool)
        if answer is None:  # the hot iterations are not counted: the cold solve starts over
            return Attempt("full", everything)
        return Attempt("full", everything, iterations=max(solution.iterations, 0), answer=answer)

    def _solve_full(
        self, qp: QP, prediction: Prediction, attempt: Attempt, timing: Timing
    ) -> Attempt:
        """Step 6: the full QP, certified, after ``attempt`` found no answer; else an error."""
        start = time.perf_counter()
        x = primal_start(self.config, self.adapter, prediction.warm_x)
        warm = WarmStart(x=x) if x is not None else None
        solution = self._full_solution(qp, warm)
        if not solution.optimal and warm is not None:  # a bad warm start must not cost the answer
            solution = self._full_solution(qp, None)
        # += : after a failed hot solve, its time stays counted with the cold one's.
        timing.full += time.perf_counter() - start
        answer = self._full_answer(qp, solution, timing)
        if answer is None:
            if solution.status in (STATUS_INFEASIBLE, STATUS_UNBOUNDED):
                raise_for_status(solution, qp)  # the QP at θ has no optimum at all
            failure = f"{self.config.solver}: status {solution.status!r}, {solution.raw_status!r}"
            return self._gate.exact_path(qp, attempt, timing, failure)
        return attempt.on_whole_qp("full", qp.m, solution.iterations, answer)

    def _full_solution(self, qp: QP, warm: WarmStart | None) -> Solution:
        """The backend's full-QP answer, certified but not checked (``solution.certificate``)."""
        return solve_qp(
            qp,
            self.config.solver,
            warm,
            self.config.settings,
            tolerances=self.tolerances,
            check=False,
        )

    def _full_answer(self, qp: QP, solution: Solution, timing: Timing) -> Answer | None:
        """The full solve's answer, polished; an uncertified one only if polishing certifies it."""
        if solution.x is None or solution.y is None:
            return None
        if solution.optimal and solution.certificate is not None:
            answer = Answer(solution.x, solution.y, solution.y_eq, solution.certificate)
            return self._polisher.polished(qp, answer, timing)
        return self._polisher.rescued(qp, solution.x, solution.y, timing)

    # -- the analytic path (paper Section III-D) --------------------------------------------

    def _analytic_path(
        self, theta: ArrayLike, prediction: Prediction, timing: Timing
    ) -> Attempt | QP | None:
        """The KKT solve of the likely rows as equalities, accepted only when it certifies.

        Returns the accepted :class:`Attempt`; else the QP at θ (built on the
        way) for the other paths; ``None`` with ``analytic=False``.
        """
        analytic = self._analytic
        if analytic is None:
            return None
        if analytic.kernel is not None:  # any set, in one compiled call
            accepted = self._try_kernel(theta, prediction, timing)
            return accepted if accepted is not None else self._build(theta, timing)
        qp = self._build(theta, timing)  # equality rows or a semidefinite P
        accepted = self._try_analytic(theta, qp, prediction, timing)
        return accepted if accepted is not None else qp

    def _try_kernel(
        self, theta: ArrayLike, prediction: Prediction, timing: Timing
    ) -> Attempt | None:
        """The range-space kernel on the likely rows (solve, certificate, repair rounds).

        Returns the :class:`Attempt` when certified at the loop's profile and at
        ``exact``, else ``None`` (the kernel's failure code, or a certificate that
        fails the loop's profile): the QP is then built for the other paths.
        """
        assert self._analytic is not None
        start = time.perf_counter()
        found = self._analytic.certified(theta, prediction.likely, self.tolerances)
        # += : this attempt stays counted when the reduced or full solve follows it
        timing.solve += time.perf_counter() - start
        if isinstance(found, int):  # a Failure code: no certified answer on this guess
            return None
        x, y, working, rounds, certificate = found
        if not (certificate.optimal and certificate.exact):
            return None
        answer = Answer(x, y, None, certificate, True)
        return Attempt("analytic", working, rounds, reduced_solve_time=timing.solve, answer=answer)

    def _try_analytic(
        self, theta: ArrayLike, qp: QP, prediction: Prediction, timing: Timing
    ) -> Attempt | None:
        """The analytic path on the built QP (no kernel): the KKT solve, then :func:`certify`."""
        assert self._analytic is not None
        start = time.perf_counter()
        active = prediction.likely
        candidate = self._analytic.solve(theta, active, qp)
        timing.solve += time.perf_counter() - start
        if candidate is None:
            return None
        start = time.perf_counter()
        x, y, y_eq = candidate
        certificate = certify(qp, x, y, self.tolerances, y_eq=y_eq)
        timing.verify += time.perf_counter() - start
        if not (certificate.optimal and certificate.exact):  # the right set's KKT point is exact
            return None
        answer = Answer(x, y, y_eq, certificate, True)
        return Attempt("analytic", active, reduced_solve_time=timing.solve, answer=answer)


def _result(attempt: Attempt, prediction: Prediction, timing: Timing) -> Result:
    """The :class:`Result` of an attempt with a certified answer (the one place one is built)."""
    answer = attempt.answer
    assert answer is not None
    return Result(
        x=answer.x,
        y=answer.y,
        y_eq=answer.y_eq,
        path=attempt.path,
        kept=attempt.kept,
        predicted=prediction.predicted,
        rounds=attempt.rounds,
        iterations=attempt.iterations,
        timing=timing,
        certificate=answer.certificate,
        reduced_solve_time=attempt.reduced_solve_time,
    )
