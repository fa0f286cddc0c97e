"""``tmpc figures``: the paper's figures, drawn from the result CSVs (pure functions of them).

>>> from pathlib import Path
>>> from tmpc.outputs.figures import Inputs, draw_all
>>> drawn = draw_all(Inputs(Path("results"), Path("datasets")), Path("figures"))  # doctest: +SKIP
>>> drawn.paths, drawn.notes  # doctest: +SKIP

=============================  =================================  ======================
file stem (``.png``, ``.pdf``)  content                            input
=============================  =================================  ======================
``fig1_times_upkie``           paper Fig. 1: Upkie, 7 solvers     ``speedups.csv``
``fig4_times_crazyflie``       paper Fig. 4: Crazyflie            ``speedups.csv``
``fig5_times_atlas``           paper Fig. 5: Atlas                ``speedups.csv``
``fig3_reduction``             paper Fig. 3: rows removed         ``accuracy.csv`` /
                                                                  ``speedups.csv``, cards
``fig6_accuracy``              paper Fig. 6: six models           ``accuracy.csv``
``closed_loop_<robot>``        trajectories and per-step time     ``closed_loop.csv``
``time_breakdown``             stages of TransformerMPC           ``sweep.csv``
=============================  =================================  ======================

``nmpc_time_vs_k`` is drawn by ``tmpc bench nmpc`` itself and not redrawn here.
A missing input skips its figure with a note; nothing else is skipped.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from tmpc.outputs.schemas import PAPER_FIGURE, ROBOTS, Inputs, ordered

__all__ = [
    "NMPC_STEM",
    "DrawnFigures",
    "Inputs",
    "add_arguments",
    "draw_all",
    "run",
    "stem",
]

#: The figure ``tmpc bench nmpc`` draws (reused, never redrawn).
NMPC_STEM = "nmpc_time_vs_k"


def stem(kind: str, robot: str | None = None) -> str:
    """File stem of a figure: ``kind`` in times, reduction, accuracy, closed_loop, breakdown."""
    if kind == "times":
        if robot is None:
            raise ValueError("the timing figures are per robot: pass robot")
        return f"fig{PAPER_FIGURE.get(robot, 0)}_times_{robot}"
    if kind == "closed_loop":
        return f"closed_loop_{robot}"
    return {"reduction": "fig3_reduction", "accuracy": "fig6_accuracy"}.get(kind, "time_breakdown")


@dataclass
class DrawnFigures:
    """What :func:`draw_all` did.

    Attributes
    ----------
    paths:
        Files written (PNG and PDF of each figure).
    notes:
        One line per figure skipped, saying which input was missing.
    """

    paths: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _draw(drawn: DrawnFigures, out: Path, name: str, make: Callable[[], Any]) -> None:
    from tmpc.outputs.figures.style import save

    drawn.paths.extend(save(make(), out, name))


def draw_all(inputs: Inputs, out: Path) -> DrawnFigures:
    """Every figure whose inputs exist, into ``out``; notes for the others."""
    from tmpc.outputs.figures.learning import accuracy_figure, reduction_figure, reduction_values
    from tmpc.outputs.figures.solve_times import breakdown_figure, timing_figure
    from tmpc.outputs.figures.trajectories import closed_loop_figure

    drawn = DrawnFigures()
    speedups, sweep = inputs.csv("speedups.csv"), inputs.csv("sweep.csv")
    accuracy, closed = inputs.csv("accuracy.csv"), inputs.csv("closed_loop.csv")
    if speedups is None:
        drawn.notes.append(f"skipped Fig. 1/4/5 (timings): {inputs.path('speedups.csv')} missing")
    else:
        for robot in ordered(speedups["robot"], ROBOTS):
            _draw(drawn, out, stem("times", robot), partial(timing_figure, speedups, robot))
    cards = inputs.cards()
    values = reduction_values(accuracy, speedups, cards)
    if len(values) and values.drop(columns=["robot", "paper"]).notna().any().any():
        _draw(drawn, out, stem("reduction"), partial(reduction_figure, values))
    else:
        drawn.notes.append(
            "skipped Fig. 3 (reduction): no accuracy.csv, speedups.csv or dataset cards "
            f"in {inputs.results} / {inputs.data}"
        )
    if accuracy is None:
        drawn.notes.append(f"skipped Fig. 6 (accuracy): {inputs.path('accuracy.csv')} missing")
    else:
        _draw(drawn, out, stem("accuracy"), partial(accuracy_figure, accuracy))
    if closed is None:
        drawn.notes.append(
            f"skipped the closed-loop figures: {inputs.path('closed_loop.csv')} missing"
        )
    else:
        for robot in ordered(closed["robot"], ROBOTS):
            name = stem("closed_loop", robot)
            _draw(drawn, out, name, partial(closed_loop_figure, closed, robot))
    if sweep is None or not (sweep["method"] == "tmpc").any():
        drawn.notes.append(f"skipped the time breakdown: {inputs.path('sweep.csv')} missing")
    else:
        _draw(drawn, out, stem("breakdown"), partial(breakdown_figure, sweep))
    if not (out / f"{NMPC_STEM}.png").exists():
        drawn.notes.append(f"note: {out / NMPC_STEM}.png is drawn by `tmpc bench nmpc`, not here")
    return drawn


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI options of ``tmpc figures``."""
    parser.add_argument("--results", type=Path, default=Path("results"), help="CSV folder")
    parser.add_argument("--data", type=Path, default=Path("datasets"), help="datasets (cards)")
    parser.add_argument("--out", type=Path, default=Path("figures"), help="figure folder")


def run(args: argparse.Namespace) -> int:
    """Entry point of ``tmpc figures``: draw, then print what was written and skipped."""
    drawn = draw_all(Inputs(args.results, args.data), args.out)
    for path in drawn.paths:
        print(f"wrote {path}")
    for note in drawn.notes:
        print(note)
    return 0
