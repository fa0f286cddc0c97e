"""One (protocol, robot, solver) block of ``tmpc bench accounting``: the paper's accounting.

On the first ``n_instances`` test instances (:func:`block_forms`), for each
form of the QP — ``condensed`` (the robot's own QP) and ``sparse`` (states as
variables, the dynamics as equalities: :func:`tmpc.robots.sparse_form.sparse_form`)
— four methods are timed, interleaved round-robin
(:func:`tmpc.experiments.clock.round_robin`), ``repeats`` passes, one thread:

``full``
    the backend on the full QP: adapter setup + solve (``Solution.total_time``,
    the sweep's ``t_solve`` of ``full``): the paper's t_MPC;
``reduced``
    the reduced path of :class:`~tmpc.control.loop.TransformerMPC` without repair
    (:class:`~tmpc.control.reduced.ReducedPath`, the loop's own code): the QP of
    the rows the trained predictor keeps (at its coverage threshold), solved by
    the same backend with the loop's starts (Π^w's warm start, the likely rows
    as working set, where the backend uses them), its answer verified on every
    row of the full QP and polished (or rescued) as the loop does. Counted as
    the sweep's ``tmpc_paper``: ``t_RMPC + (1 − accepted)·t_MPC``, with
    ``t_RMPC`` the adapter time of the reduced solve and ``accepted`` whether
    that path ends with an answer certified on the full QP;
``oracle``
    the same with the true active set (and z*) of the dataset as the prediction,
    handed to the backend as the loop hands a prediction (working set, primal start);
``oracle_cold``
    the QP of the true active rows solved cold, as the full QP is: the effect of
    removing rows alone (a backend that a primal start slows down — qpOASES on
    Atlas's sparse form — is faster so). The ceiling is the better of the two.

Inference, building the QP, verification and polishing are left out of the
times, as the paper's formula leaves them out (there is no repair round: a
rejected reduced answer costs the full solve); the predictions are computed once per
instance before timing. Each method's time per instance is the median over the
passes of that solver-only time. Every answer is certified on the full QP of
its form (the loop's tolerance profile); a rejected reduced answer counts with
the full solve's answer, and an uncertified answer or an error is a row with
``certified`` false (its reason in ``error``), never dropped. Π^w's warm start
(a condensed ``U``) is lifted to the sparse ``z`` by the dynamics
(:meth:`~tmpc.robots.sparse_form.SparseForm.lift`).
"""

from __future__ import annotations

import functools
import statistics
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from tmpc.config import progress_bar
from tmpc.errors import TmpcError
from tmpc.experiments.clock import Timed, round_robin, single_thread
from tmpc.learn.predictor import OraclePredictor, Predictor
from tmpc.qp.parametric import ParametricQP
from tmpc.robots.sparse_form import SparseForm

__all__ = ["FORMS", "METHODS", "BlockForms", "FormMethods", "LiftedPredictor", "block_forms",
           "measure_block"]  # fmt: skip

#: The two forms of the QP, and the four methods timed on each.
FORMS = ("condensed", "sparse")
METHODS = ("full", "reduced", "oracle", "oracle_cold")

FloatArray = NDArray[np.float64]


class LiftedPredictor(Predictor):
    """``predictor`` for the sparse form: the same row probabilities, Π^w's ``U`` lifted to z."""

    def __init__(self, predictor: Predictor, form: SparseForm) -> None:
        self.inner, self.form = predictor, form
        self.name, self.threshold = predictor.name, predictor.threshold
        self.n_params, self.n_rows = predictor.n_params, predictor.n_rows

    def predict(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        probabilities, warm = self.inner.predict(theta)
        return probabilities, None if warm is None else self.form.lift(warm, theta)


@dataclass
class FormMethods:
    """One form of the block's QP, its instances and the predictions the reduced QPs use.

    Attributes
    ----------
    qp:
        The form's parametric QP (the robot's own for ``condensed``).
    qps:
        The QP of each instance.
    predictions:
        ``{method: [...]}`` for the reduced methods: one
        :class:`~tmpc.control.types.Prediction` per instance, of the trained predictor
        (``reduced``) or of the true active sets (``oracle``, ``oracle_cold``).
    z_star:
        ``(k, n)`` optimal decisions of the instances in this form.
    paths:
        The reduce → solve → verify → polish (:class:`~tmpc.control.reduced.ReducedPath`,
        the loop's code) of each reduced method: the loop's starts, none for ``oracle_cold``.
    """

    qp: ParametricQP
    qps: list[Any]
    predictions: dict[str, list[Any]]
    z_star: FloatArray
    paths: dict[str, Any]


@dataclass
class BlockForms:
    """The block's instances, forms and controller parts.

    Attributes
    ----------
    thetas, instances, fingerprint:
        θ and dataset index of each instance, and the dataset's fingerprint.
    pipeline:
        The trained TransformerMPC (its backend, settings, tolerances and config).
    forms:
        The measured forms by name.
    unavailable:
        Each form that could not be built → why.
    """

    thetas: FloatArray
    instances: NDArray[np.int64]
    fingerprint: str
    pipeline: Any
    forms: dict[str, FormMethods]
    unavailable: dict[str, str]


def _predictions(predictor: Predictor, thetas: FloatArray) -> list[Any]:
    """The loop's step 1 for every θ (untimed: the paper's accounting leaves inference out)."""
    from tmpc.control.types import Prediction

    out = []
    for theta in thetas:
        probabilities, warm = predictor.predict(theta)
        out.append(Prediction(probabilities, probabilities >= predictor.threshold, warm))
    return out


def _form(pipeline: Any, qp: ParametricQP, thetas: FloatArray,
          predictors: tuple[Predictor, Predictor], z: FloatArray) -> FormMethods:  # fmt: skip
    """A form with its instances and the predictions of (trained, oracle) predictors."""
    trained, oracle = (_predictions(p, thetas) for p in predictors)
    predictions = {"reduced": trained, "oracle": oracle, "oracle_cold": oracle}
    qps = qp.instantiate_batch(thetas)
    return FormMethods(qp, qps, predictions, z, _paths(pipeline, qp))


def block_forms(
    config: Any, robot: str, solver: str, protocol: str, sparse: Callable[[Any], SparseForm]
) -> BlockForms:
    """The test instances of ``<data_dir>/<protocol>/<robot>`` and every form's predictions.

    ``sparse(robot)`` gives the robot's sparse form (cached by the caller); a
    :class:`~tmpc.errors.TmpcError` it raises makes the form unavailable, with its message.
    """
    from tmpc.control.loop import TransformerMPC
    from tmpc.experiments.sweep_setup import load_test_split

    dataset, test = load_test_split(
        config.data_dir, protocol, robot, config.split_seed, config.n_instances
    )
    thetas, active, z = dataset.theta[test], dataset.active[test], dataset.z[test]
    pipeline = TransformerMPC.load(config.model_dir / protocol / robot, solver=solver)
    oracle = OraclePredictor(thetas, active, z)
    forms = {"condensed": _form(pipeline, pipeline.qp, thetas, (pipeline.predictor, oracle), z)}
    unavailable: dict[str, str] = {}
    if "sparse" in config.forms:
        try:
            form = sparse(pipeline.robot)
        except TmpcError as error:
            unavailable["sparse"] = str(error)
        else:
            lifted = form.lift(z, thetas)
            predictors = (LiftedPredictor(pipeline.predictor, form),
                          OraclePredictor(thetas, active, lifted))  # fmt: skip
            forms["sparse"] = _form(pipeline, form.qp, thetas, predictors, lifted)
    forms = {name: forms[name] for name in config.forms if name in forms}
    return BlockForms(thetas, dataset.index[test], dataset.fingerprint, pipeline, forms,
                      unavailable)  # fmt: skip


def _paths(pipeline: Any, qp: ParametricQP) -> dict[str, Any]:
    """The reduced methods' :class:`~tmpc.control.reduced.ReducedPath` on ``qp``: the loop's
    own (its starts and polishing), and one that starts the backend cold (``oracle_cold``)."""
    from dataclasses import replace

    from tmpc.control.polishing import Polisher
    from tmpc.control.reduced import ReducedPath
    from tmpc.qp.polish import CholeskyKKT

    config, adapter = pipeline.config, pipeline.adapter
    kkt = CholeskyKKT.maybe(qp.P) if config.polish else None
    polisher = Polisher(config.polish, adapter.exact_vertex, pipeline.tolerances, kkt)
    cold = replace(config, use_warm_start=False, use_working_set=False)
    loop, plain = (
        ReducedPath(adapter, c, pipeline.settings, pipeline.tolerances, polisher)
        for c in (config, cold)
    )
    return {"reduced": loop, "oracle": loop, "oracle_cold": plain}


def _calls(block: BlockForms) -> dict[str, Callable[[int], Any]]:
    """``{"<form>:<method>": call(i)}``: the call each method makes for instance ``i``."""
    adapter, settings = block.pipeline.adapter, block.pipeline.settings
    calls: dict[str, Callable[[int], Any]] = {}
    for name, form in block.forms.items():
        calls[f"{name}:full"] = functools.partial(_solve_full, adapter, settings, form.qps)
        for method, predictions in form.predictions.items():
            calls[f"{name}:{method}"] = functools.partial(
                _solve_reduced, form.paths[method], form.qps, predictions
            )
    return calls


def _solve_full(adapter: Any, settings: dict[str, Any], qps: list[Any], i: int) -> Any:
    """The backend alone on the full QP of instance ``i`` (a :class:`Solution`)."""
    return adapter.solve(qps[i], None, settings)


def _solve_reduced(reduced: Any, qps: list[Any], predictions: list[Any], i: int) -> Any:
    """The loop's reduced path on instance ``i`` without repair: reduce, solve, verify, then
    polish (or rescue an answer repair cannot help), as the loop does (an ``Attempt``)."""
    from tmpc.control.types import Timing

    timing = Timing()
    return reduced.finish(qps[i], reduced.solve(qps[i], predictions[i], timing), timing)


def _full_row(
    block: BlockForms, form: FormMethods, i: int, timed: Timed[Any]
) -> tuple[dict[str, Any], FloatArray | None]:
    """The full solve's median solver time (t_MPC), certified on every pass; and its answer."""
    from tmpc.qp.certificate import certify

    qp, tolerances = form.qps[i], block.pipeline.tolerances
    seconds, failure, x = [], "", None
    for outcome in timed.outcomes:
        if isinstance(outcome, TmpcError):
            failure = failure or str(outcome)
            continue
        seconds.append(outcome.total_time)
        if outcome.x is None or outcome.y is None or outcome.status != "optimal":
            failure = failure or f"status {outcome.status}: {outcome.raw_status}"
            continue
        certificate = certify(qp, outcome.x, outcome.y, tolerances, y_eq=outcome.y_eq)
        if not certificate.optimal:
            failure = failure or f"not certified: {', '.join(certificate.failures())}"
        x = outcome.x
    return _row(form, i, seconds, failure, x, rows_kept=qp.m), x


def _reduced_row(
    form: FormMethods, i: int, timed: Timed[Any], full: dict[str, Any], full_x: Any
) -> dict[str, Any]:
    """A reduced QP's median ``t_RMPC + (1 − accepted)·t_MPC``; rejected, the full answer."""
    seconds, failure, x, accepted, kept = [], "", None, [], 0
    for outcome in timed.outcomes:
        if isinstance(outcome, TmpcError):
            failure = failure or str(outcome)
            continue
        answer = outcome.answer  # set by verify exactly when certified on the full QP
        accepted.append(answer is not None)
        seconds.append(outcome.reduced_solve_time + (0.0 if answer is not None else full["time"]))
        kept = int(outcome.kept.sum())
        if answer is None and not full["certified"]:
            failure = failure or f"reduced answer rejected, full solve failed: {full['error']}"
        x = answer.x if answer is not None else full_x
    row = _row(form, i, seconds, failure, x, rows_kept=kept)
    row["accepted"] = bool(accepted) and all(accepted)
    return row


def _row(
    form: FormMethods, i: int, seconds: list[float], failure: str, x: Any, rows_kept: int
) -> dict[str, Any]:
    """The columns every method's row has."""
    z_star = form.z_star[i]
    dz = np.nan
    if x is not None:
        dz = float(np.max(np.abs(x - z_star)) / max(1.0, float(np.max(np.abs(z_star)))))
    return {
        "time": statistics.median(seconds) if seconds else np.nan,
        "certified": not failure and x is not None,
        "rows_kept": rows_kept,
        "dz": dz,
        "error": failure,
    }


def measure_block(block: BlockForms, config: Any, label: str) -> pd.DataFrame:
    """Every form's methods on every instance of ``block``, one row per (form, instance, method)."""
    n = block.thetas.shape[0]
    bar = progress_bar(total=n, desc=label, quiet=config.quiet, leave=False)
    with single_thread(), bar:
        timed = round_robin(_calls(block), n, config.repeats, config.warmup, lambda _: bar.update())
    rows = []
    for name, form in block.forms.items():
        for i in range(n):
            full, full_x = _full_row(block, form, i, timed[f"{name}:full"][i])
            by_method = {"full": full}
            for method in METHODS[1:]:
                by_method[method] = _reduced_row(
                    form, i, timed[f"{name}:{method}"][i], full, full_x
                )
            for method, row in by_method.items():
                rows.append({"form": name, "instance": int(block.instances[i]), "method": method,
                             **row})  # fmt: skip
    return pd.DataFrame(rows)
