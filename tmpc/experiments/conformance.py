"""``tmpc bench solvers``: qpbenchmark's 62 MPC problems with every solver, certified.

Each (problem, solver) pair is solved ``--repeats`` times through
:func:`tmpc.solvers.solve` (``check=False``) and every answer is certified at
the solver's tolerance (:data:`tmpc.solvers.CERTIFY_TOLERANCES`). BLAS is
pinned to one thread (``threadpoolctl``), each solver is warmed up on every
problem family first (untimed), and times are the adapters' own
``time.perf_counter`` measurements: ``setup_time`` (conversion and backend
setup) and ``solve_time`` (the backend's solve call).

Writes ``<out>/solvers.csv`` (tidy, one row per solve: problem, family,
solver, repeat, status, certified, expected_failure, residuals, setup_time,
solve_time, iterations, raw_status) and ``<out>/solvers_run/run.json``
(config, commit, versions, CPU), and prints per solver: success rate
(certified answers / solves), median and mean solve time and median setup
time over the certified solves, median iterations.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tmpc.config import progress_bar
from tmpc.errors import ConfigError
from tmpc.solvers import solver_name

__all__ = ["COLUMNS", "SolversSettings", "family_of", "run", "summarise"]

#: Certificate columns of ``solvers.csv`` (NaN when the solver gave no answer).
RESIDUALS = ("primal_residual", "dual_residual", "dual_sign", "complementarity", "duality_gap")
#: Columns of ``solvers.csv``: the solve, its outcome, its certificate, its cost.
COLUMNS = (
    "problem", "family", "solver", "repeat", "status", "certified", "expected_failure",
    *RESIDUALS,
    "setup_time", "solve_time", "iterations", "warm_start_used", "raw_status",
)  # fmt: skip


@dataclass(frozen=True)
class SolversSettings:
    """Settings of ``tmpc bench solvers``.

    Attributes
    ----------
    solvers:
        Backends to run (default: the seven and the installed extras).
    problems:
        qpbenchmark problem names or family prefixes (default: all 62).
    repeats:
        Timed solves per (problem, solver), >= 1.
    out:
        Folder of ``solvers.csv`` and ``solvers_run/run.json`` (created).
    quiet:
        No progress bar.
    """

    solvers: tuple[str, ...] = ()
    problems: tuple[str, ...] = ()
    repeats: int = 5
    out: Path = Path("results")
    quiet: bool = False

    def __post_init__(self) -> None:
        if self.repeats < 1:
            raise ConfigError(f"--repeats must be >= 1, got {self.repeats}")
        object.__setattr__(self, "solvers", tuple(map(solver_name, self.solvers)))


def family_of(problem: str) -> str:
    """``"WHLIPBAL7"`` → ``"WHLIPBAL"``."""
    match = re.fullmatch(r"([A-Za-z_]+?)(\d*)", problem)
    return match.group(1) if match else problem


def _choose_solvers(names: tuple[str, ...]) -> list[str]:
    from tmpc.solvers import EXTRA_SOLVERS, SOLVERS, available_solvers

    installed = available_solvers()
    if not names:
        return [s for s in SOLVERS + EXTRA_SOLVERS if s in installed]
    missing = [s for s in names if s not in installed]
    if missing:
        raise ConfigError(
            f"--solvers: {', '.join(missing)} not available; installed: {', '.join(installed)}"
        )
    return list(names)


def _choose_problems(wanted: tuple[str, ...]) -> list[str]:
    from tmpc.qp.qpbenchmark import problem_names

    names = problem_names()
    if not wanted:
        return names
    chosen = [n for n in names if any(n == w or family_of(n) == w for w in wanted)]
    if not chosen:
        requested = ",".join(wanted)
        raise ConfigError(f"--problems {requested!r} matches none of {', '.join(names[:5])}, ...")
    return chosen


def _record(problem: str, solver: str, repeat: int, solution: Any) -> dict[str, Any]:
    from tmpc.solvers import CONFORMANCE_EXCEPTIONS

    certificate = solution.certificate
    residuals = dict.fromkeys(RESIDUALS, float("nan"))
    if certificate is not None:
        residuals = {
            "primal_residual": certificate.primal_residual,
            "dual_residual": certificate.dual_residual,
            "dual_sign": certificate.dual_sign,
            "complementarity": certificate.complementarity,
            "duality_gap": certificate.duality_gap,
        }
    return {
        "problem": problem,
        "family": family_of(problem),
        "solver": solver,
        "repeat": repeat,
        "status": solution.status,
        "certified": bool(solution.optimal),
        "expected_failure": (solver, problem) in CONFORMANCE_EXCEPTIONS,
        **residuals,
        "setup_time": solution.setup_time,
        "solve_time": solution.solve_time,
        "iterations": solution.iterations,
        "warm_start_used": solution.warm_start_used,
        "raw_status": str(solution.raw_status),
    }


def _warm_up(solvers: list[str], problems: dict[str, Any]) -> None:
    """Solve one problem of each family with each solver, untimed (imports, caches)."""
    from tmpc.solvers import solve

    first: dict[str, Any] = {}
    for name, qp in problems.items():
        first.setdefault(family_of(name), qp)
    for solver in solvers:
        for qp in first.values():
            solve(qp, solver, check=False)


def benchmark(
    solvers: list[str], problems: list[str], repeats: int, progress: bool
) -> list[dict[str, Any]]:
    """One record per solve, for every (problem, solver, repeat)."""
    from threadpoolctl import threadpool_limits

    from tmpc.qp.qpbenchmark import load_problem
    from tmpc.solvers import solve

    loaded = {name: load_problem(name) for name in problems}
    records = []
    with threadpool_limits(limits=1):
        _warm_up(solvers, loaded)
        bar = progress_bar(total=len(problems) * len(solvers), quiet=not progress, unit="pair")
        for name, qp in loaded.items():
            for solver in solvers:
                for repeat in range(repeats):
                    records.append(_record(name, solver, repeat, solve(qp, solver, check=False)))
                bar.update()
        bar.close()
    return records


def summarise(frame: Any) -> Any:
    """Per solver: success rate, solve-time median and mean (certified solves), iterations."""
    import pandas as pd

    rows = []
    for solver, group in frame.groupby("solver", sort=False):
        good = group[group["certified"]]
        pairs = group.groupby("problem")["certified"].all()
        rows.append(
            {
                "solver": solver,
                "success_rate": float(group["certified"].mean()),
                "problems_certified": f"{int(pairs.sum())}/{pairs.size}",
                "median_solve_ms": 1e3 * float(good["solve_time"].median()),
                "mean_solve_ms": 1e3 * float(good["solve_time"].mean()),
                "median_setup_ms": 1e3 * float(good["setup_time"].median()),
                "median_iterations": float(good["iterations"].median()),
                "known_exceptions": int(group.loc[group["repeat"] == 0, "expected_failure"].sum()),
            }
        )
    return pd.DataFrame(rows)


def run(settings: SolversSettings) -> int:
    """Run the benchmark, write the CSV and ``run.json``, print the table."""
    import pandas as pd

    from tmpc.provenance import write_run_info

    solvers = _choose_solvers(settings.solvers)
    problems = _choose_problems(settings.problems)
    progress = not settings.quiet
    records = benchmark(solvers, problems, settings.repeats, progress)
    frame = pd.DataFrame.from_records(records, columns=list(COLUMNS))
    out = settings.out
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "solvers.csv", index=False)
    config = {"solvers": solvers, "problems": problems, "repeats": settings.repeats}
    write_run_info(out / "solvers_run", config, command="tmpc bench solvers", threads=1)
    table = summarise(frame)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    unexpected = frame[~frame["certified"] & ~frame["expected_failure"]]
    if not unexpected.empty:
        pairs = sorted(set(zip(unexpected["solver"], unexpected["problem"], strict=True)))
        print(f"uncertified beyond the known exceptions: {pairs}", file=sys.stderr)
    print(f"wrote {out / 'solvers.csv'} ({len(frame)} solves)")
    return 0 if unexpected.empty else 1
