"""``tmpc bench nmpc``: nonlinear MPC among K obstacles — full, reduced, merged.

Generates (or reuses) a dataset of solved NMPCs and the obstacle transformer
(work folder ``runs/nmpc/<name>``), then solves the same test scenes per K with
every method of :mod:`tmpc.nmpc.experiment`, single-threaded (BLAS and torch
pinned to one thread). Writes

* the tidy CSV (``--out``, default ``results/nmpc.csv``): one row per
  (K, instance, method, device) with outcome, feasibility and KKT verdicts for
  the full problem, the largest obstacle violation over all K obstacles and
  stages, the objective gap to the full NMPC, kept obstacles, repair rounds and
  the time of each phase;
* ``<out folder>/nmpc_run/run.json``: config, commit, versions, CPU and GPU
  names, model validation metrics;
* ``figures/nmpc_time_vs_k.png`` and ``.pdf``;

and prints the summary table (medians and means per K and method).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tmpc.config import from_dict, load_yaml

__all__ = ["NMPCBenchSettings", "plot", "run", "summarise"]

#: Decimals of the summary columns.
ROUNDING = {"median_ms": 2, "mean_ms": 2, "speedup": 2, "kept": 1, "rounds": 2}
ROUNDING.update({name: 1 for name in ("success_%", "kkt_%", "fallback_%", "worse_%", "better_%")})


@dataclass(frozen=True)
class NMPCBenchSettings:
    """Settings of ``tmpc bench nmpc``.

    Attributes
    ----------
    config:
        YAML file with :class:`tmpc.nmpc.experiment.BenchConfig` fields (problem,
        scenario, dataset, model, K values, methods; default: its defaults).
    out:
        Path of the tidy CSV; ``nmpc_run/run.json`` goes beside it.
    figures:
        Folder of ``nmpc_time_vs_k.png`` and ``.pdf``.
    work:
        Folder of the NMPC dataset and model (default ``runs/nmpc/<config name>``).
    instances:
        Test scenes per K (default: the config's).
    retrain:
        Generate the dataset and train the model again, even when up to date.
    quiet:
        No progress bars.
    """

    config: Path | None = None
    out: Path = Path("results/nmpc.csv")
    figures: Path = Path("figures")
    work: Path | None = None
    instances: int | None = None
    retrain: bool = False
    quiet: bool = False


def run(settings: NMPCBenchSettings) -> int:
    """Entry point of ``tmpc bench nmpc``."""
    from tmpc.config import apply_overrides
    from tmpc.experiments.clock import single_thread
    from tmpc.nmpc.experiment import COLUMNS, BenchConfig, prepare_model, run_experiment
    from tmpc.nmpc.problem import NMPCProblem
    from tmpc.nmpc.solve import NMPCSolver
    from tmpc.provenance import write_run_info

    values: dict[str, Any] = load_yaml(settings.config) if settings.config else {}
    config = from_dict(BenchConfig, values, where="nmpc bench config")
    if settings.instances is not None:
        overrides = {"instances": settings.instances}
        config = apply_overrides(config, overrides, where="nmpc bench config")
    work = settings.work or Path("runs") / "nmpc" / config.name
    with single_thread():
        solver = NMPCSolver(NMPCProblem(config.problem))
        model, _ = prepare_model(config, work, solver, settings.retrain, settings.quiet)
        rows = run_experiment(config, model, solver, settings.quiet)
        frame = pd.DataFrame(rows, columns=COLUMNS)
    out = settings.out
    out.parent.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out, index=False)
    write_run_info(
        out.parent / "nmpc_run",
        config,
        command="tmpc bench nmpc",
        csv=str(out),
        devices=_devices(),
        model_metrics=model.metrics,
    )
    paths = plot(frame, settings.figures)
    print(summarise(frame).to_string(index=False))
    print(f"model validation: {_format_metrics(model.metrics)}")
    print(f"wrote {out} and {', '.join(str(p) for p in paths)}")
    return 0


def _devices() -> dict[str, Any]:
    import torch

    from tmpc.provenance import cpu_model

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {"cpu": cpu_model(), "cuda": gpu, "torch_threads": 1}


def _format_metrics(metrics: dict[str, float]) -> str:
    return ", ".join(f"{k}={v:.3g}" for k, v in metrics.items())


def summarise(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (K, method, device): time, speed-up over full, success, violation, gap.

    ``speedup`` is the ratio of mean times (full / method); ``max_violation`` is
    over the answers that passed verification (the CSV has every answer);
    ``kept`` is the mean over answers from a reduced NLP; ``worse_%`` and
    ``better_%`` are the shares of scenes whose cost is above or below the full
    NMPC's by more than 1e-6 (relative): another local optimum of the
    non-convex problem, or the conservatism of a merged constraint.
    """
    full_mean = frame[frame["method"] == "full"].groupby("obstacles")["seconds_total"].mean()
    reduced = ("reduced", "repaired", "unmerged", "full")

    def block(group: pd.DataFrame) -> pd.Series:
        k = int(group["obstacles"].iloc[0])
        seconds = group["seconds_total"]
        gap = group["objective_gap"].dropna()
        ok = group[group["success"].astype(bool)]
        return pd.Series(
            {
                "n": len(group),
                "median_ms": 1e3 * seconds.median(),
                "mean_ms": 1e3 * seconds.mean(),
                "speedup": full_mean.get(k, np.nan) / seconds.mean(),
                "success_%": 100 * group["success"].mean(),
                "kkt_%": 100 * group["kkt"].mean(),
                "max_violation": ok["max_violation"].max() if len(ok) else np.nan,
                "kept": group.loc[group["outcome"].isin(reduced), "kept"].mean(),
                "rounds": group["rounds"].mean(),
                "fallback_%": 100 * group["outcome"].isin(["fallback", "failed"]).mean(),
                "worse_%": 100 * (gap > 1e-6).mean() if len(gap) else np.nan,
                "better_%": 100 * (gap < -1e-6).mean() if len(gap) else np.nan,
                "median_gap": gap.median() if len(gap) else np.nan,
                "worst_gap": gap.iloc[np.argmax(np.abs(gap.to_numpy()))] if len(gap) else np.nan,
            }
        )

    keys = ["obstacles", "method", "device"]
    table = frame.groupby(keys, sort=False)[list(frame.columns)].apply(block).reset_index()
    table["n"] = table["n"].astype(int)
    return table.round(ROUNDING)


def plot(frame: pd.DataFrame, folder: Path) -> list[Path]:
    """Median solve time and kept obstacles vs K per method; writes png and pdf."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.4))
    curves: list[tuple[list[str], pd.Series, str]] = []
    for (method, device), group in frame.groupby(["method", "device"], sort=False):
        label = method if device == "cpu" else f"{method} ({device})"
        stats = group.groupby("obstacles")["seconds_total"].quantile([0.25, 0.5, 0.75]).unstack()
        ks = stats.index.to_numpy()
        line = left.plot(ks, 1e3 * stats[0.5], marker="o", label=label)[0]
        left.fill_between(
            ks, 1e3 * stats[0.25], 1e3 * stats[0.75], alpha=0.15, color=line.get_color()
        )
        reduced = group[group["outcome"].isin(["reduced", "repaired", "unmerged", "full"])]
        kept = reduced.groupby("obstacles")["kept"].mean()
        same = [c for c in curves if c[1].index.equals(kept.index) and np.allclose(c[1], kept)]
        if same:  # methods with equal counts share one line and one legend entry
            same[0][0].append(label)
        else:
            curves.append(([label], kept, line.get_color()))
    for k, (labels, kept, colour) in enumerate(curves):  # dodged sideways to stay visible
        dodge = 1.0 + 0.04 * (k - (len(curves) - 1) / 2)
        right.plot(kept.index * dodge, kept.to_numpy(), marker="os^Dv<>"[k % 7], color=colour,
                   linestyle=("-", "--", "-.", ":")[k % 4], label=" = ".join(labels),
                   markerfacecolor="none")  # fmt: skip
    active = frame[frame["method"] == "full"].groupby("obstacles")["active"].mean()
    right.plot(active.index, active.to_numpy(), "k--", label="active at the full optimum")
    left.set(
        xscale="log", yscale="log", xlabel="obstacles K", ylabel="solve time [ms] (median, IQR)"
    )
    right.set(
        xscale="log",
        yscale="log",
        xlabel="obstacles K",
        ylabel="obstacles in the answering NLP (mean)",
    )
    left.set_title("NMPC solve time vs K (verify, repair included)")
    right.set_title("kept obstacles (equal counts share a line; points dodged)")
    right.legend(fontsize=7, title="method", title_fontsize=7)
    for axis in (left, right):
        axis.grid(True, which="both", alpha=0.3)
    left.legend(fontsize=7)
    fig.tight_layout()
    paths = [folder / "nmpc_time_vs_k.png", folder / "nmpc_time_vs_k.pdf"]
    for path in paths:
        fig.savefig(path, dpi=150)
    plt.close(fig)
    return paths
