"""The sweep's per-method timing of one (robot, solver) block.

For each robot and solver, on the first ``n_instances`` instances of the dataset's test
split (the paper averages over 500), with BLAS and PyTorch on one thread and
after warm-up solves, each instance is timed with every method, interleaved
(so that drift of a shared machine hits all methods alike), ``repeats``
times, keeping the median (and, for the pipelines, the timing breakdown of
the median repeat):

``full``
    instantiate the QP for θ + the backend alone, cold (adapter setup + solve).
``full_warm``
    the same with the backend's own warm start from the predicted z (only
    backends that consume a primal start use it; ``warm_start_used`` says).
``full_hot``
    the full QP through the backend's persistent workspace, where it has one
    (DAQP's ``Model`` with ``P`` factored once, qpOASES' hot start): how an
    expert runs these solvers inside an MPC loop. Instances are the test split
    in order, not consecutive MPC steps, so a hot start starts from an
    unrelated previous answer: before every repeat the previous instance is
    re-solved (untimed), so that no repeat starts from its own optimum.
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
    (``PipelineConfig.hot_fallback``); where the backend has one. Like
    ``full_hot``, every repeat starts from the workspace the previous
    instance left.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from tmpc.errors import TmpcError
from tmpc.experiments.clock import median_time, single_thread
from tmpc.experiments.sweep_setup import BlockContext, SweepSettings, block_context

__all__ = ["METHODS", "PIPELINE_METHODS", "PLAIN_METHODS", "instance_rows", "run_block"]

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


def _time_full(
    ctx: BlockContext,
    theta: np.ndarray,
    warm: Any,
    repeats: int,
    previous_qp: Any = None,
) -> tuple[float, Any]:
    """Median time of the plain full solve; hot (persistent workspace) when ``previous_qp``.

    A hot solve starts from the workspace the previous test instance left
    (re-solved untimed before every repeat), never from this instance's own
    optimum, which a repeat would otherwise hand it for free.
    """
    from tmpc.qp.certificate import certify

    adapter = ctx.pipeline.adapter
    settings = ctx.pipeline.settings
    qp = ctx.pipeline.qp.instantiate(theta)
    hot = previous_qp is not None

    def call() -> Any:
        instance = ctx.pipeline.qp.instantiate(theta)
        if hot:
            return ctx.sequence.solve(instance)
        return adapter.solve(instance, warm, settings)

    before = (lambda: ctx.sequence.solve(previous_qp)) if hot else None
    seconds, solution = median_time(call, repeats, before=before)
    certificate = None
    if solution.x is not None and solution.status == "optimal":
        certificate = certify(
            qp, solution.x, solution.y, ctx.pipeline.tolerances, y_eq=solution.y_eq
        )
    return seconds, (solution, certificate)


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
    pipeline: Any,
    theta: np.ndarray,
    z_star: np.ndarray,
    objective: float,
    repeats: int,
    before: Any = None,
) -> dict[str, Any]:
    try:
        _, result = median_time(lambda: pipeline.solve(theta), repeats, before=before)
    except TmpcError as error:
        return {"status": "failed", "certified": False, "error": str(error)}
    timing = result.timing
    return {
        "time": timing.total,
        "t_inference": timing.inference,
        "t_build": timing.build,
        "t_solve": timing.solve,
        "t_verify": timing.verify,
        "t_repair": timing.repair,
        "t_full": timing.full,
        "t_polish": timing.polish,
        "t_reduced_adapter": result.reduced_solve_time,
        "status": "optimal",
        **_record(result, z_star, objective),
    }


def instance_rows(ctx: BlockContext, i: int, repeats: int) -> list[dict[str, Any]]:
    """All methods on instance ``i``, interleaved."""
    from tmpc.qp.solution import WarmStart

    theta, z_star, objective = ctx.thetas[i], ctx.z_star[i], float(ctx.objective[i])
    rows: dict[str, dict[str, Any]] = {}
    seconds, (solution, certificate) = _time_full(ctx, theta, None, repeats)
    rows["full"] = _full_row(solution, certificate, seconds, z_star, objective)
    _, warm_x = ctx.pipeline.predictor.predict(theta)
    warm = WarmStart(x=warm_x) if warm_x is not None else None
    seconds, (solution_w, certificate_w) = _time_full(ctx, theta, warm, repeats)
    rows["full_warm"] = _full_row(solution_w, certificate_w, seconds, z_star, objective)
    # hot methods start from the workspace of the previous test instance (the last one
    # before the first); instances share P, G, so any hot workspace accepts this QP
    previous_qp = ctx.pipeline.qp.instantiate(ctx.thetas[i - 1])
    if ctx.sequence is not None:
        seconds, (solution_h, certificate_h) = _time_full(ctx, theta, None, repeats, previous_qp)
        rows["full_hot"] = _full_row(solution_h, certificate_h, seconds, z_star, objective)
    rows["tmpc"] = _pipeline_row(ctx.pipeline, theta, z_star, objective, repeats)
    rows["oracle"] = _pipeline_row(ctx.oracle, theta, z_star, objective, repeats)
    rows["kkt"] = _pipeline_row(ctx.analytic, theta, z_star, objective, repeats)
    if ctx.analytic_hot is not None:
        hot = ctx.analytic_hot

        def restore() -> None:  # the workspace as the previous instance left it
            hot.hot_workspace.solve(previous_qp)

        rows["kkt_hot"] = _pipeline_row(hot, theta, z_star, objective, repeats, before=restore)
    tmpc = rows["tmpc"]
    if "t_reduced_adapter" in tmpc:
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
    from tqdm import tqdm

    ctx = block_context(config, robot, solver, protocol)
    n = ctx.thetas.shape[0]
    with single_thread():
        for i in range(min(config.warmup, n)):
            instance_rows(ctx, i, 1)
        rows = []
        for i in tqdm(range(n), desc=f"{protocol}/{robot}/{solver}", disable=config.quiet, leave=False):
            rows.extend(instance_rows(ctx, i, config.repeats))
    frame = pd.DataFrame(rows)
    frame.insert(0, "solver", solver)
    frame.insert(0, "robot", robot)
    frame.insert(0, "protocol", protocol)
    frame["m"] = ctx.pipeline.qp.m
    frame["n"] = ctx.pipeline.qp.n
    frame["dataset"] = ctx.fingerprint
    return frame
