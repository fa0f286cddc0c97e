"""``tmpc bench sweep``: every robot × every solver, full QP vs TransformerMPC.

For each robot and solver, on the first ``n`` instances of the dataset's test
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

Rows of ``results/sweep.csv`` are keyed by (robot, instance, solver, method)
and carry every timing component, rows kept, path, certificate residuals,
``|z − z*|`` and the objective gap. A failure is a row with its reason, never
dropped. Each (robot, solver) block is stored under ``<out>/sweep_parts`` as
soon as it is done, so an interrupted sweep resumes where it stopped.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tmpc.config import apply_overrides, from_dict, load_yaml, to_dict
from tmpc.errors import ConfigError, DataNotFoundError, TmpcError
from tmpc.experiments.clock import median_time, single_thread
from tmpc.provenance import write_run_info

__all__ = [
    "METHODS",
    "PIPELINE_METHODS",
    "PLAIN_METHODS",
    "SweepConfig",
    "add_arguments",
    "run",
    "run_sweep",
]

METHODS = ("full", "full_warm", "full_hot", "tmpc", "tmpc_paper", "oracle", "kkt", "kkt_hot")
#: Methods that run the plain backend, and those that run TransformerMPC (and must certify).
PLAIN_METHODS = ("full", "full_warm", "full_hot")
PIPELINE_METHODS = ("tmpc", "oracle", "kkt", "kkt_hot")

#: Version of the timing protocol; stored blocks of another version are re-measured.
#: 2: a pipeline row's breakdown is the median repeat's; ``full_hot`` starts from the
#: previous instance's workspace on every repeat. 3: the ``kkt_hot`` method.
PROTOCOL = 3


@dataclass(frozen=True)
class SweepConfig:
    """Settings of the solver sweep.

    Attributes
    ----------
    robots:
        Robot names.
    solvers:
        Backend names.
    n_instances:
        Test-split instances per robot (the paper: 500).
    repeats:
        Timed repetitions per (instance, method); the median is kept.
    warmup:
        Untimed instances solved with every method first.
    data_dir:
        Folder holding one dataset folder per robot (``<data_dir>/<robot>``).
    model_dir:
        Folder holding one ``tmpc train`` output per robot (``<model_dir>/<robot>``).
    split_seed:
        Seed of the dataset's train/test split (must match training).
    max_repair_rounds:
        Repair rounds of the pipeline before the full solve.
    """

    robots: tuple[str, ...] = ("upkie", "crazyflie", "atlas")
    solvers: tuple[str, ...] = ("cvxopt", "daqp", "ecos", "highs", "piqp", "proxqp", "qpoases")
    n_instances: int = 500
    repeats: int = 3
    warmup: int = 10
    data_dir: Path = Path("data")
    model_dir: Path = Path("models")
    split_seed: int = 0
    max_repair_rounds: int = 2
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.n_instances <= 0 or self.repeats <= 0 or self.warmup < 0:
            raise ConfigError("n_instances and repeats must be > 0 and warmup >= 0")

    def key(self) -> str:
        """Hash of everything a stored (robot, solver) block depends on."""
        relevant = {k: v for k, v in to_dict(self).items() if k not in ("robots", "solvers")}
        relevant["protocol"] = PROTOCOL
        return hashlib.sha256(json.dumps(relevant, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class _Context:
    """What one (robot, solver) block needs, built once."""

    robot: Any
    thetas: np.ndarray
    z_star: np.ndarray
    objective: np.ndarray
    instances: np.ndarray
    pipeline: Any
    oracle: Any
    analytic: Any
    fingerprint: str
    sequence: Any = None
    analytic_hot: Any = None


def _context(config: SweepConfig, robot_name: str, solver: str) -> _Context:
    from tmpc.control.loop import PipelineConfig, TransformerMPC
    from tmpc.datasets.store import load_dataset
    from tmpc.learn.predictor import OraclePredictor

    dataset = load_dataset(config.data_dir / robot_name)
    test = dataset.split(config.split_seed).test[: config.n_instances]
    if test.size == 0:
        raise DataNotFoundError(f"the test split of {dataset.path} is empty")
    model_path = config.model_dir / robot_name
    pipeline = TransformerMPC.load(
        model_path, solver=solver, max_repair_rounds=config.max_repair_rounds
    )
    qp = pipeline.qp
    oracle_predictor = OraclePredictor(dataset.theta[test], dataset.active[test], dataset.z[test])
    base = PipelineConfig(solver=solver, max_repair_rounds=config.max_repair_rounds)
    oracle = TransformerMPC(qp, oracle_predictor, config=base)
    analytic = TransformerMPC(
        qp, pipeline.predictor, config=PipelineConfig(**{**base.__dict__, "analytic": True})
    )
    frequent = _frequent_sets(dataset.active[dataset.split(config.split_seed).train])
    analytic.warm_analytic(frequent)
    sequence = getattr(pipeline.adapter, "sequence", None)
    analytic_hot = None
    if sequence is not None:
        hot_config = PipelineConfig(**{**base.__dict__, "analytic": True, "hot_fallback": True})
        analytic_hot = TransformerMPC(qp, pipeline.predictor, config=hot_config)
        analytic_hot.warm_analytic(frequent)
    return _Context(
        pipeline.robot,
        dataset.theta[test],
        dataset.z[test],
        dataset.objective[test],
        dataset.index[test],
        pipeline,
        oracle,
        analytic,
        dataset.fingerprint,
        sequence(pipeline.settings) if sequence is not None else None,
        analytic_hot,
    )


def _frequent_sets(active: np.ndarray, count: int = 256) -> list[np.ndarray]:
    """The ``count`` most frequent active sets of the training split (the analytic path's
    solution maps are precomputed for them, as MLOPT does with its strategies)."""
    sets, counts = np.unique(active, axis=0, return_counts=True)
    return list(sets[np.argsort(-counts, kind="stable")[:count]])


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
    ctx: _Context,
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


def _instance_rows(ctx: _Context, i: int, repeats: int) -> list[dict[str, Any]]:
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


def run_block(config: SweepConfig, robot: str, solver: str, quiet: bool = False) -> pd.DataFrame:
    """Every method on every test instance for one (robot, solver)."""
    from tqdm import tqdm

    ctx = _context(config, robot, solver)
    n = ctx.thetas.shape[0]
    with single_thread():
        for i in range(min(config.warmup, n)):
            _instance_rows(ctx, i, 1)
        rows = []
        for i in tqdm(range(n), desc=f"{robot}/{solver}", disable=quiet, leave=False):
            rows.extend(_instance_rows(ctx, i, config.repeats))
    frame = pd.DataFrame(rows)
    frame.insert(0, "solver", solver)
    frame.insert(0, "robot", robot)
    frame["m"] = ctx.pipeline.qp.m
    frame["n"] = ctx.pipeline.qp.n
    frame["dataset"] = ctx.fingerprint
    return frame


def run_sweep(config: SweepConfig, out: Path, quiet: bool = False) -> pd.DataFrame:
    """The whole sweep, resumable; writes ``sweep.csv`` and ``speedups.csv`` into ``out``."""
    from tmpc.experiments.speedups import speedup_table

    parts = out / "sweep_parts"
    parts.mkdir(parents=True, exist_ok=True)
    key = config.key()
    frames = []
    for robot in config.robots:
        for solver in config.solvers:
            path = parts / f"{robot}__{solver}.csv"
            stamp = path.with_suffix(".json")
            if path.exists() and stamp.exists() and json.loads(stamp.read_text()).get("key") == key:
                frames.append(pd.read_csv(path))
                continue
            start = time.perf_counter()
            frame = run_block(config, robot, solver, quiet)
            frame.to_csv(path.with_suffix(".tmp"), index=False)
            path.with_suffix(".tmp").replace(path)
            stamp.write_text(json.dumps({"key": key, "seconds": time.perf_counter() - start}))
            frames.append(frame)
            if not quiet:
                print(_block_summary(frame))
    sweep = pd.concat(frames, ignore_index=True)
    sweep.to_csv(out / "sweep.csv", index=False)
    table = speedup_table(sweep)
    table.to_csv(out / "speedups.csv", index=False)
    write_run_info(out / "sweep_run", config)
    return sweep


def _block_summary(frame: pd.DataFrame) -> str:
    means = frame.groupby("method")["time"].mean()
    full = means.get("full", float("nan"))
    parts = [f"{m}={means[m] * 1e3:.3f}ms ({full / means[m]:.2f}x)" for m in METHODS if m in means]
    uncertified = int((~frame["certified"].astype(bool)).sum())
    return (
        f"{frame['robot'].iloc[0]}/{frame['solver'].iloc[0]}: "
        + ", ".join(parts)
        + (f"; {uncertified} uncertified rows" if uncertified else "")
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI options of ``tmpc bench sweep``."""
    parser.add_argument("--config", type=Path, help="YAML file with SweepConfig fields")
    parser.add_argument("--robots", nargs="+", help="robots (default: all three)")
    parser.add_argument("--solvers", nargs="+", help="solvers (default: the paper's seven)")
    parser.add_argument("--n", type=int, dest="n_instances", help="test instances per robot")
    parser.add_argument("--repeats", type=int, help="timed repetitions (median kept)")
    parser.add_argument("--data", type=Path, dest="data_dir", help="datasets folder")
    parser.add_argument("--models", type=Path, dest="model_dir", help="models folder")
    parser.add_argument("--out", type=Path, default=Path("results"), help="results folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    """Entry point of ``tmpc bench sweep``."""
    values: dict[str, Any] = load_yaml(args.config) if args.config else {}
    config = from_dict(SweepConfig, values, where="sweep config")
    overrides = {
        name: getattr(args, name)
        for name in ("robots", "solvers", "n_instances", "repeats", "data_dir", "model_dir")
        if getattr(args, name) is not None
    }
    config = apply_overrides(config, overrides, where="sweep config")
    sweep = run_sweep(config, args.out, args.quiet)
    from tmpc.experiments.speedups import format_table

    print(format_table(pd.read_csv(args.out / "speedups.csv")))
    uncertified = ~sweep["certified"].astype(bool)
    accelerated = int((uncertified & sweep["method"].isin(PIPELINE_METHODS)).sum())
    plain = int((uncertified & sweep["method"].isin(PLAIN_METHODS)).sum())
    print(
        f"uncertified answers of TransformerMPC ({', '.join(PIPELINE_METHODS)}): {accelerated}; "
        f"failures of the plain solvers ({', '.join(PLAIN_METHODS)}): {plain}"
    )
    return 0
