"""The dataset card: what a dataset holds, how it was made, on what machine.

:func:`build_card` reads a finished dataset folder (chunks and chunk logs) and
returns the card as plain data; :func:`write_card` writes it as ``card.json``
and ``card.md``. The statistics are those that say whether a dataset is
informative for active-set learning: how often the active set is empty, how
many rows are active (mean, max), how many distinct active sets occur and how
concentrated they are, how often each row is active.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.datasets.store import load_arrays, load_dataset, read_chunk_logs, write_json
from tmpc.provenance import portable_path, relative_paths, run_info

__all__ = ["active_set_statistics", "build_card", "card_markdown", "time_statistics", "write_card"]


def active_set_statistics(
    active: NDArray[np.bool_],
    labels: Sequence[str],
    strongly_active: NDArray[np.bool_] | None = None,
    top: int = 10,
) -> dict[str, Any]:
    """Statistics of the ``(N, m)`` active masks of a dataset.

    Returns fraction of empty active sets, mean/median/max active rows, the
    mean fraction of rows inactive (the paper's "reduction of inactive
    constraints"), the number of distinct active sets, how many occur once,
    the ``top`` most frequent sets (count, fraction, rows), per-row activity
    frequency (with ``labels``), and, given ``strongly_active``, the
    degenerate (weakly active) rows.
    """
    active = np.asarray(active, dtype=bool)
    N, m = active.shape
    if N == 0:
        return {"instances": 0, "rows": m}
    sizes = active.sum(axis=1)
    packed = np.packbits(active, axis=1)
    sets, first, counts = np.unique(packed, axis=0, return_index=True, return_counts=True)
    order = np.lexsort((first, -counts))  # most frequent first, ties by first occurrence
    frequency = active.mean(axis=0)
    most = [
        {
            "count": int(counts[i]),
            "fraction": float(counts[i] / N),
            "size": int(sizes[first[i]]),
            "rows": [labels[int(r)] for r in np.flatnonzero(active[first[i]])],
        }
        for i in order[:top]
    ]
    stats: dict[str, Any] = {
        "instances": N,
        "rows": m,
        "fraction_empty": float(np.mean(sizes == 0)),
        "mean_active": float(sizes.mean()),
        "median_active": float(np.median(sizes)),
        "max_active": int(sizes.max()),
        "fraction_rows_inactive": float(1.0 - sizes.mean() / m) if m else 1.0,
        "distinct_active_sets": int(sets.shape[0]),
        "active_sets_seen_once": int(np.sum(counts == 1)),
        "top_sets_coverage": float(counts[order[:top]].sum() / N),
        "rows_never_active": int(np.sum(frequency == 0)),
        "most_frequent_sets": most,
        "row_frequency": [
            {"row": i, "label": labels[i], "frequency": float(frequency[i])} for i in range(m)
        ],
    }
    if strongly_active is not None:
        weak = active & ~np.asarray(strongly_active, dtype=bool)
        stats["mean_weakly_active"] = float(weak.sum(axis=1).mean())
        stats["fraction_with_weakly_active"] = float(np.mean(weak.any(axis=1)))
    return stats


def time_statistics(seconds: Sequence[float]) -> dict[str, float | int]:
    """Count, mean, median, 95th percentile and max of durations in seconds."""
    values = np.asarray(seconds, dtype=float)
    if values.size == 0:
        return {"count": 0}
    return {
        "count": int(values.size),
        "mean_s": float(values.mean()),
        "median_s": float(np.median(values)),
        "p95_s": float(np.percentile(values, 95)),
        "max_s": float(values.max()),
    }


def build_card(folder: Path | str, run: dict[str, Any] | None = None) -> dict[str, Any]:
    """The card of the dataset in ``folder``; ``run`` adds this invocation's facts.

    ``run`` holds e.g. the wall time, workers, scheduler and machine load of
    the command that finished the dataset. The card is committed, so it holds
    no machine path: ``path`` and any path in the config or ``run`` are
    relative to the repository root when inside it, else only the folder's
    name (:func:`tmpc.provenance.portable_path`). The chunks and their logs are
    verified on the way (:mod:`tmpc.datasets.store`): a corrupt or missing
    one raises a :class:`~tmpc.errors.TmpcError` naming the file.
    """
    folder = Path(folder)
    data = load_dataset(folder)
    extra = load_arrays(
        folder, ("dual_sign", "complementarity", "iterations", "attempts", "polished")
    )
    meta, logs = data.meta, read_chunk_logs(folder)
    labels = meta.get("row_labels") or [f"row[{i}]" for i in range(data.active.shape[1])]
    failures = [f for log in logs for f in log["failures"]]
    times: dict[str, list[float]] = {}
    for log in logs:
        for solver, seconds in zip(log["solvers"], log["solve_time"], strict=True):
            times.setdefault(solver, []).append(seconds)
    solvers, solver_counts = np.unique(data.solver, return_counts=True)
    requested = int(meta["generation"]["n"])
    return {
        "robot": data.robot,
        "path": portable_path(folder),
        "fingerprint": data.fingerprint,
        "instances": {
            "requested": requested,
            "stored": len(data),
            "failed": len(failures),
            "closed_loop_steps_lost": int(sum(log.get("lost", 0) for log in logs)),
        },
        "problem": {k: meta[k] for k in ("n_params", "n_variables", "n_rows", "n_equalities")},
        "config": relative_paths({"robot": meta["robot_config"], "generation": meta["generation"]}),
        "active_sets": active_set_statistics(data.active, labels, data.strongly_active),
        "episodes": episode_statistics(data),
        "certificates": {
            "tolerances": meta["generation"]["tolerances"],
            "solver_counts": {str(s): int(c) for s, c in zip(solvers, solver_counts, strict=True)},
            "needed_fallback": int(np.sum(extra["attempts"] > 1)),
            "polished": int(np.sum(extra["polished"])),
            "max_primal_residual": _max(data.primal_residual),
            "max_dual_residual": _max(data.dual_residual),
            "max_duality_gap": _max(data.duality_gap),
            "max_dual_sign": _max(extra["dual_sign"]),
            "max_complementarity": _max(extra["complementarity"]),
            "mean_iterations": float(extra["iterations"].mean()) if len(data) else None,
        },
        "solve_time": {solver: time_statistics(t) for solver, t in sorted(times.items())},
        "failures": {"count": len(failures), "indices": [f["index"] for f in failures][:100]},
        "timing": {"chunk_seconds_total": float(sum(log["seconds"] for log in logs))},
        "run": relative_paths(run or {}),
        "provenance": run_info(),
    }


def episode_statistics(data: Any) -> dict[str, Any] | None:
    """Closed-loop data: episodes, and the empty-set share had episodes been shorter.

    An episode of ``L`` steps is the first ``L`` steps of a longer one from the
    same initial state, so ``empty_share_if_steps[L]`` (the share of empty
    active sets among steps ``< L``) is exactly the share a dataset generated
    with ``episode_steps = L`` would have. Later steps are nearer the target,
    where no constraint is active: the share grows with ``L``. ``None`` for
    i.i.d. data.
    """
    if data.protocol != "closed_loop" or not len(data):
        return None
    steps = int(data.meta["generation"]["episode_steps"])
    empty = ~data.active.any(axis=1)
    lengths = sorted({n for n in (1, 5, 10, 20, 25, 50, 100, 200) if n < steps} | {steps})
    return {
        "episode_steps": steps,
        "episodes": int(np.unique(data.episodes).size),
        "empty_share_if_steps": {str(n): float(empty[data.steps < n].mean()) for n in lengths},
    }


def _max(values: NDArray[np.float64]) -> float | None:
    return float(values.max()) if values.size else None


def _sci(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2e}"


def _pct(value: float) -> str:
    return f"{100 * value:.1f} %"


def _summary_lines(card: dict[str, Any]) -> list[str]:
    a, i, gen = card["active_sets"], card["instances"], card["config"]["generation"]
    lines = [
        f"# Dataset card: {card['robot']}",
        "",
        f"`{card['path']}` — fingerprint `{card['fingerprint']}`, generated by "
        f"`tmpc data` ({gen['sampler']} sampler, seed {gen['seed']}, solver {gen['solver']}, "
        f"fallbacks {', '.join(gen['fallback_solvers']) or 'none'}, "
        f"tolerance profile `{gen['tolerances']}`).",
        "",
        "| | |",
        "|---|---|",
        f"| instances requested / stored / failed | {i['requested']} / {i['stored']} / "
        f"{i['failed']} |",
        f"| decision variables n, rows m, parameters d | {card['problem']['n_variables']}, "
        f"{card['problem']['n_rows']}, {card['problem']['n_params']} |",
    ]
    if not a.get("instances"):
        return lines
    return [
        *lines,
        f"| empty active set | {_pct(a['fraction_empty'])} |",
        f"| active rows: mean / median / max | {a['mean_active']:.2f} / "
        f"{a['median_active']:.0f} / {a['max_active']} |",
        f"| rows inactive (mean) | {_pct(a['fraction_rows_inactive'])} |",
        f"| distinct active sets (seen once) | {a['distinct_active_sets']} "
        f"({a['active_sets_seen_once']}) |",
        f"| top-{len(a['most_frequent_sets'])} sets cover | {_pct(a['top_sets_coverage'])} |",
        f"| rows never active | {a['rows_never_active']} of {a['rows']} |",
        f"| weakly active rows (mean) | {a.get('mean_weakly_active', float('nan')):.3f} |",
        *_episode_lines(card.get("episodes")),
    ]


def _episode_lines(episodes: dict[str, Any] | None) -> list[str]:
    if not episodes:
        return []
    shares = episodes["empty_share_if_steps"]
    text = ", ".join(f"{n}: {_pct(shares[n])}" for n in sorted(shares, key=int))
    return [
        f"| closed-loop episodes (steps each) | {episodes['episodes']} "
        f"({episodes['episode_steps']}) |",
        f"| empty active set with episodes of L steps (L: share) | {text} |",
    ]


def _active_set_lines(a: dict[str, Any], rows: int) -> list[str]:
    if not a.get("instances"):
        return []
    lines = [
        "",
        "## Most frequent active sets",
        "",
        "| count | fraction | size | rows |",
        "|---:|---:|---:|---|",
    ]
    for s in a["most_frequent_sets"]:
        shown = ", ".join(s["rows"][:12]) + (" …" if len(s["rows"]) > 12 else "")
        lines.append(f"| {s['count']} | {_pct(s['fraction'])} | {s['size']} | {shown or '∅'} |")
    lines += ["", f"## Most frequently active rows (top {rows})", "", "| row | frequency |"]
    lines.append("|---|---:|")
    ranked = sorted(a["row_frequency"], key=lambda r: (-r["frequency"], r["row"]))
    return lines + [f"| {r['label']} | {_pct(r['frequency'])} |" for r in ranked[:rows]]


def _solver_lines(card: dict[str, Any]) -> list[str]:
    c = card["certificates"]
    lines = [
        "",
        "## Solvers and certificates",
        "",
        f"Answers per solver: {c['solver_counts']}; needed a fallback: {c['needed_fallback']}; "
        f"polished to an exact active set (tmpc.qp.polish): {c['polished']}; "
        f"failed (not stored): {card['failures']['count']}.",
        f"Max residuals: primal {_sci(c['max_primal_residual'])}, "
        f"dual {_sci(c['max_dual_residual'])}, gap {_sci(c['max_duality_gap'])}, "
        f"complementarity {_sci(c['max_complementarity'])} "
        f"(tolerance profile `{c['tolerances']}`).",
        "",
        "| solver | count | mean | median | p95 | max |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for solver, t in card["solve_time"].items():
        lines.append(
            f"| {solver} | {t['count']} | {t['mean_s'] * 1e3:.3f} ms | {t['median_s'] * 1e3:.3f} ms"
            f" | {t['p95_s'] * 1e3:.3f} ms | {t['max_s'] * 1e3:.3f} ms |"
        )
    return lines


def _run_lines(card: dict[str, Any]) -> list[str]:
    prov = card["provenance"]
    return [
        "",
        "## Run and machine",
        "",
        f"- chunk seconds (sum over workers): {card['timing']['chunk_seconds_total']:.1f} s",
        *(f"- {key}: {value}" for key, value in card["run"].items()),
        f"- CPU: {prov['cpu']} ({prov['cpu_count']} cores); Python {prov['python']}; "
        f"commit {prov['git_commit']}; {prov['date']}",
        "- packages: " + ", ".join(f"{k} {v}" for k, v in prov["packages"].items()),
        "",
    ]


def card_markdown(card: dict[str, Any], rows: int = 20) -> str:
    """The card as Markdown: summary, active sets, top ``rows`` rows, solvers, machine."""
    return "\n".join(
        _summary_lines(card)
        + _active_set_lines(card["active_sets"], rows)
        + _solver_lines(card)
        + _run_lines(card)
    )


def write_card(folder: Path | str, run: dict[str, Any] | None = None) -> dict[str, Any]:
    """Build the card of ``folder`` and write ``card.json`` and ``card.md``; returns it."""
    folder = Path(folder)
    card = build_card(folder, run)
    write_json(folder / "card.json", card)
    (folder / "card.md").write_text(card_markdown(card))
    return card
