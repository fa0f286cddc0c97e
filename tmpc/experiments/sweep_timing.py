"""The sweep's per-method timing of one (robot, solver) block.

For each robot and solver, on the first ``n_instances`` instances of the dataset's test
split (the paper averages over 500; closed-loop data: whole test episodes in time
order), with BLAS and PyTorch on one thread, every method is timed as **wall time
around the call a user makes** (``time.perf_counter_ns``; for the pipelines that is
:meth:`TransformerMPC.solve`, not the sum of its ``Timing`` stages), by
:func:`~tmpc.experiments.clock.round_robin`: untimed warm-up rounds on the last
instances, then ``repeats`` separate passes over the whole stream, every method
once per instance in a rotating order, so that no method sees one θ twice in a row
(which would warm the backends' caches and hand a hot start its own
optimum). Per (instance, method) the median pass is kept, with the timing
breakdown of that pass for the pipelines:

``full``
    instantiate the QP for θ + the backend alone, cold (adapter setup + solve).
``full_warm``
    the same with the backend's own warm start from the predicted z (only
    backends that consume a primal start use it; ``warm_start_used`` says).
``full_hot``
    the full QP through the backend's persistent workspace, where it has one
    (DAQP's ``Model`` with ``P`` factored once, qpOASES' hot start): how an
    expert runs these solvers inside an MPC loop. Each call starts from the
    workspace the method's previous call left: the previous instance of the
    stream (in closed loop, the previous time step; i.i.d., an unrelated θ).
    Absent for the other backends.
``tmpc``
    :meth:`TransformerMPC.solve` end to end: inference + build + reduced solve
    + verification + repair/full.
``tmpc_paper``
    the paper's accounting, per instance ``t_RMPC + (1 − accepted)·t_MPC``
    with ``t_RMPC`` the adapter time of the first reduced solve and ``t_MPC``
    the adapter time of ``full``; its mean is the paper's
    ``α·t_RMPC + (1 − α)(t_RMPC + t_MPC)`` with α the fraction accepted on the
    first reduced solve. It leaves out inference, QP building and verification.
``oracle``
    the pipeline with the true active set as its prediction (the bound any
    predictor can reach), end to end.
``kkt``
    the analytic path (paper Section III-D) end to end, falling back to the
    reduced/full solves when the certificate fails.
``kkt_hot``
    the analytic path falling back to the full QP through the backend's
    persistent workspace, started from the predicted working set
    (``PipelineConfig.hot_fallback``); where the backend has one. Its
    workspace is as its own previous calls left it.

``full_warm`` is handed the predicted z (computed before the timing): it measures
the backend's use of a warm start, not a controller.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from tmpc.config import progress_bar
from tmpc.errors import TmpcError
from tmpc.experiments.clock import Timed, round_robin, single_thread
from tmpc.experiments.sweep_setup import BlockContext, SweepSettings, block_context

__all__ = [
    "METHODS",
    "PIPELINE_METHODS",
    "PLAIN_METHODS",
    "instance_rows",
    "method_calls",
    "run_block",
]

METHODS = ("full", "full_warm", "full_hot", "tmpc", "tmpc_paper", "oracle", "kkt", "kkt_hot")
#: Methods that run the plain backend, and those that run TransformerMPC (and must certify).
PLAIN_METHODS = ("full", "full_warm", "full_hot")
PIPELINE_METHODS = ("tmpc", "oracle", "kkt", "kkt_hot")


def _record(result: Any, z_star: np.ndarray, objective: float) -> dict[str, Any]:
    certificate = result.certificate
    return {
        "path": result.path,
        "rows_kept": int(result.kept.sum()),
        "rows_predicted": int(result.predicted.sum()),
        "rounds": result.rounds,
        "iterations": result.iterations,
        "certified": bool(certificate.optimal),
        "primal_residual": certificate.primal_residual,
        "dual_residual": certificate.dual_residual,
        "duality_gap": certificate.duality_gap,
        "dz": float(np.max(np.abs(result.x - z_star)) / max(1.0, float(np.max(np.abs(z_star))))),
        "objective_gap": abs(certificate.objective - objective) / max(1.0, abs(objective)),
    }


def _full_row(
    solution: Any, certificate: Any, seconds: float, z_star: np.ndarray, objective: float
) -> dict[str, Any]:
    row: dict[str, Any] = {
        "time": seconds,
        "t_solve": solution.total_time,
        "t_build": max(seconds - solution.total_time, 0.0),
        "path": "full",
        "iterations": solution.iterations,
        "warm_start_used": solution.warm_start_used,
        "status": solution.status,
        "certified": bool(certificate is not None and certificate.optimal),
    }
    if certificate is not None:
        assert solution.x is not None
        row.update(
            primal_residual=certificate.primal_residual,
            dual_residual=certificate.dual_residual,
            duality_gap=certificate.duality_gap,
            dz=float(np.max(np.abs(solution.x - z_star)) / max(1.0, float(np.max(np.abs(z_star))))),
            objective_gap=abs(certificate.objective - objective) / max(1.0, abs(objective)),
        )
    else:
        row["error"] = f"status {solution.status}: {solution.raw_status}"
    return row


def _pipeline_row(
    outcome: Any, seconds: float, z_star: np.ndarray, objective: float
) -> dict[str, Any]:
    """A row of a TransformerMPC method: wall ``time``, the call's stage breakdown, its record."""
    if isinstance(outcome, TmpcError):
        return {"time": seconds, "status": "failed", "certified": False, "error": str(outcome)}
    timing = outcome.timing
    return {
        "time": seconds,
        "t_inference": timing.inference,
        "t_build": timing.build,
        "t_solve": timing.solve,
        "t_verify": timing.verify,
        "t_repair": timing.repair,
        "t_full": timing.full,
        "t_polish": timing.polish,
        "t_reduced_adapter": outcome.reduced_solve_time,
        "status": "optimal",
        **_record(outcome, z_star, objective),
    }


def _plain_row(
    ctx: BlockContext, i: int, outcome: Any, seconds: float, z_star: np.ndarray, objective: float
) -> dict[str, Any]:
    """A row of a plain backend method; its answer is certified here, after the timing."""
    from tmpc.qp.certificate import certify

    if isinstance(outcome, TmpcError):
        return {"time": seconds, "status": "failed", "certified": False, "error": str(outcome)}
    certificate = None
    if outcome.x is not None and outcome.status == "optimal":
        qp = ctx.pipeline.qp.instantiate(ctx.thetas[i])
        certificate = certify(qp, outcome.x, outcome.y, ctx.pipeline.tolerances, y_eq=outcome.y_eq)
    return _full_row(outcome, certificate, seconds, z_star, objective)


def method_calls(ctx: BlockContext) -> dict[str, Callable[[int], Any]]:
    """The call a user makes for instance ``i``, per method (``tmpc_paper`` is derived)."""
    from tmpc.qp.solution import WarmStart

    parametric, adapter, settings = ctx.pipeline.qp, ctx.pipeline.adapter, ctx.pipeline.settings
    thetas = list(ctx.thetas)
    warm = []  # the predicted z, made before the timing: full_warm is handed it
    for theta in thetas:
        _, warm_x = ctx.pipeline.predictor.predict(theta)
        warm.append(WarmStart(x=warm_x) if warm_x is not None else None)
    calls: dict[str, Callable[[int], Any]] = {
        "full": lambda i: adapter.solve(parametric.instantiate(thetas[i]), None, settings),
        "full_warm": lambda i: adapter.solve(parametric.instantiate(thetas[i]), warm[i], settings),
    }
    sequence = ctx.sequence
    if sequence is not None:
        calls["full_hot"] = lambda i: sequence.solve(parametric.instantiate(thetas[i]))
    pipelines = {"tmpc": ctx.pipeline, "oracle": ctx.oracle, "kkt": ctx.analytic}
    if ctx.analytic_hot is not None:
        pipelines["kkt_hot"] = ctx.analytic_hot
    for name, pipeline in pipelines.items():
        calls[name] = _solver_of(pipeline, thetas)
    return calls


def _solver_of(pipeline: Any, thetas: list[np.ndarray]) -> Callable[[int], Any]:
    """``i ↦ pipeline.solve(thetas[i])`` (a closure per pipeline, not per loop variable)."""
    solve = pipeline.solve
    return lambda i: solve(thetas[i])


def instance_rows(
    ctx: BlockContext, i: int, timed: dict[str, list[Timed[Any]]]
) -> list[dict[str, Any]]:
    """The rows of instance ``i``: each method's median pass, and ``tmpc_paper``."""
    z_star, objective = ctx.z_star[i], float(ctx.objective[i])
    rows: dict[str, dict[str, Any]] = {}
    for method, records in timed.items():
        seconds, outcome = records[i].median()
        if method in PLAIN_METHODS:
            rows[method] = _plain_row(ctx, i, outcome, seconds, z_star, objective)
        else:
            rows[method] = _pipeline_row(outcome, seconds, z_star, objective)
    tmpc = rows["tmpc"]
    if "t_reduced_adapter" in tmpc and "t_solve" in rows["full"]:
        accepted = tmpc["path"] == "reduced"
        t_mpc = rows["full"]["t_solve"]
        rows["tmpc_paper"] = {
            **{k: tmpc[k] for k in ("path", "rows_kept", "certified", "status")},
            "time": tmpc["t_reduced_adapter"] + (0.0 if accepted else t_mpc),
            "t_solve": tmpc["t_reduced_adapter"],
            "t_full": 0.0 if accepted else t_mpc,
        }
    else:
        rows["tmpc_paper"] = dict(tmpc)
    return [
        {"instance": int(ctx.instances[i]), "method": method, **rows[method]}
        for method in METHODS
        if method in rows
    ]


def run_block(config: SweepSettings, robot: str, solver: str, protocol: str) -> pd.DataFrame:
    """Every method on every test instance for one (protocol, robot, solver)."""
    ctx = block_context(config, robot, solver, protocol)
    n = ctx.thetas.shape[0]
    calls = method_calls(ctx)
    label = f"{protocol}/{robot}/{solver}"
    bar = progress_bar(total=n, desc=label, quiet=config.quiet, leave=False)
    with single_thread(), bar:
        timed = round_robin(calls, n, config.repeats, config.warmup, lambda _: bar.update())
    rows = [row for i in range(n) for row in instance_rows(ctx, i, timed)]
    frame = pd.DataFrame(rows)
    frame.insert(0, "solver", solver)
    frame.insert(0, "robot", robot)
    frame.insert(0, "protocol", protocol)
    frame["m"] = ctx.pipeline.qp.m
    frame["n"] = ctx.pipeline.qp.n
    frame["dataset"] = ctx.fingerprint
    return frame
