"""``tmpc figures`` and ``tmpc report``: their settings, run by :mod:`tmpc.outputs`.

Both are pure functions of the result CSVs (:mod:`tmpc.outputs.figures`,
:mod:`tmpc.outputs.report`); this module holds their settings dataclasses and
hands them to the outputs' entry functions.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["FiguresSettings", "ReportSettings", "run_figures", "run_report"]


@dataclass(frozen=True)
class FiguresSettings:
    """Settings of ``tmpc figures``.

    Attributes
    ----------
    results:
        Folder of the result CSVs the figures are drawn from.
    data:
        Folder of the datasets (their cards give Fig. 3's active-set sizes).
    out:
        Folder the figures are written into (PNG and PDF each).
    """

    results: Path = Path("results")
    data: Path = Path("datasets")
    out: Path = Path("figures")


@dataclass(frozen=True)
class ReportSettings:
    """Settings of ``tmpc report``.

    Attributes
    ----------
    results:
        Folder of the result CSVs and run files the report reads.
    figures:
        Folder of the figures it embeds (by path relative to the report).
    data:
        Folder of the datasets (their cards).
    out:
        Path of the report (Markdown).
    readme:
        Also refresh the headline table of this README (default: none).
    """

    results: Path = Path("results")
    figures: Path = Path("figures")
    data: Path = Path("datasets")
    out: Path = Path("paper/report.md")
    readme: Path | None = None


def _namespace(settings: Any) -> argparse.Namespace:
    """The settings as the namespace the outputs' entry functions read."""
    return argparse.Namespace(
        **{f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)}
    )


def run_figures(settings: FiguresSettings) -> int:
    """Entry point of ``tmpc figures``: draw, then print what was written and skipped."""
    from tmpc.outputs.figures import run

    return int(run(_namespace(settings)) or 0)


def run_report(settings: ReportSettings) -> int:
    """Entry point of ``tmpc report``."""
    from tmpc.outputs.report import run

    return int(run(_namespace(settings)) or 0)
