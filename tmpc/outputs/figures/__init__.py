"""``tmpc figures``: the paper's figures, drawn from the result CSVs (pure functions of them).

>>> from pathlib import Path
>>> from tmpc.outputs.figures import Inputs, draw_all
>>> drawn = draw_all(Inputs(Path("results"), Path("datasets")), Path("figures"))  # doctest: +SKIP
>>> drawn.paths, drawn.notes  # doctest: +SKIP

=============================  =====================================  ==========================
file stem (``.png``, ``.pdf``)  content                                input
=============================  =====================================  ==========================
``fig1_times_upkie``           paper Fig. 1: Upkie, 7 solvers; (a)    ``speedups.csv``,
                               paper's accounting (with the oracle's  ``accounting.csv``
                               ceiling), (b) end to end               (optional)
``fig4_times_crazyflie``       paper Fig. 4: Crazyflie                ``speedups.csv``
``fig5_times_atlas``           paper Fig. 5: Atlas                    ``speedups.csv``
``fig3_reduction``             paper Fig. 3: rows removed             ``accuracy.csv`` /
                                                                      ``speedups.csv``, cards
``fig6_accuracy``              paper Fig. 6: six models and the       ``accuracy.csv``
                               naive baselines, both protocols:
                               exact accuracy (all, non-empty sets),
                               reduction at the coverage threshold
``closed_loop_<robot>``        states, inputs with bounds, active     ``closed_loop.csv``,
                               rows and time per step                 ``closed_loop_signals.csv``
``time_breakdown``             stages of TransformerMPC               ``sweep.csv``
``latency``                    p50 / p99 time per QP per method,      ``sweep.csv``
                               solver and robot
``pipeline``                   diagram of the pipeline (paper         none
                               Fig. 2's counterpart)
``step``                       one MPC step: p50 / p99 per method     ``step.csv``
                               and robot, closed loop and i.i.d.
=============================  =====================================  ==========================

Figs. 1, 3, 4, 5, the breakdown and the latency figure show the headline
protocol: the ``closed_loop`` rows when a CSV has a ``protocol`` column (a CSV
without one counts as ``iid``); Fig. 6 shows every protocol present, closed
loop first. ``closed_loop.csv`` is measured on the headline models.

``nmpc_time_vs_k`` is drawn by ``tmpc bench nmpc`` itself and not redrawn here.
A missing input skips its figure with a note; nothing else is skipped.

**Adding a figure.** Write a module here with a ``plan(tables)`` function
returning one :class:`~tmpc.outputs.figures.catalog.Planned` per figure (a
stem from :func:`stem`, registered in :data:`~tmpc.outputs.figures.catalog.STEMS`
or ``ROBOT_STEMS``, and a drawing function, or a note when an input is
missing), and add it to :func:`planners`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tmpc.outputs.figures.catalog import Planned, Tables, stem
from tmpc.outputs.schemas import Inputs

__all__ = [
    "NMPC_STEM",
    "DrawnFigures",
    "Inputs",
    "add_arguments",
    "draw_all",
    "planners",
    "run",
    "stem",
]

#: The figure ``tmpc bench nmpc`` draws (reused, never redrawn).
NMPC_STEM = "nmpc_time_vs_k"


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


def planners() -> tuple[Callable[[Tables], list[Planned]], ...]:
    """Each figure module's ``plan``, in the order the figures are drawn."""
    from tmpc.outputs.figures import diagram, latency, learning, solve_times, trajectories
    from tmpc.outputs.figures import step_latency as step

    return (
        solve_times.plan, learning.plan, trajectories.plan, latency.plan, diagram.plan, step.plan
    )  # fmt: skip


def draw_all(inputs: Inputs, out: Path) -> DrawnFigures:
    """Every figure whose inputs exist, into ``out``; notes for the others."""
    from tmpc.outputs.figures.style import save

    drawn = DrawnFigures()
    tables = Tables(inputs)
    for plan in planners():
        for planned in plan(tables):
            if planned.draw is None:
                drawn.notes.append(planned.note)
            else:
                drawn.paths.extend(save(planned.draw(), out, planned.stem))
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
