"""What every report section reads, and the Markdown helpers they share.

:class:`ReportContext` holds the inputs (:class:`tmpc.outputs.schemas.Inputs`),
caches the CSVs it has read, and knows where the figures are relative to the
report so that they are embedded by relative path. The formatting helpers
write numbers in one style everywhere (the tests parse them back):

* times in milliseconds, four significant digits (``0.1234``);
* speedups as ``3.11×`` (two decimals);
* fractions as percentages with one decimal (``93.6 %``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.schemas import Inputs

__all__ = ["ReportContext", "certified", "ms", "number", "pct", "table", "times"]


def ms(seconds: Any) -> str:
    """Seconds as milliseconds, four significant digits; ``–`` when missing."""
    if not _finite(seconds):
        return "–"
    return f"{1e3 * float(seconds):.4g}"


def times(ratio: Any) -> str:
    """A speedup as ``3.11×``; ``–`` when missing."""
    return f"{float(ratio):.2f}×" if _finite(ratio) else "–"


def pct(fraction: Any, already_percent: bool = False) -> str:
    """A fraction (or a percentage) as ``93.6 %``; ``–`` when missing."""
    if not _finite(fraction):
        return "–"
    value = float(fraction) if already_percent else 100 * float(fraction)
    return f"{value:.1f} %"


def number(value: Any, digits: int = 3) -> str:
    """A plain number with ``digits`` significant digits (scientific when tiny)."""
    if not _finite(value):
        return "–"
    value = float(value)
    if value != 0 and abs(value) < 1e-3:
        return f"{value:.{max(digits - 1, 0)}e}"
    return f"{value:.{digits}g}"


def certified(frame: pd.DataFrame) -> pd.Series:
    """The ``certified`` column as booleans (``True``/``"True"``; missing counts as not)."""
    return frame["certified"].astype(str).str.lower().eq("true")


def _finite(value: Any) -> bool:
    try:
        return value is not None and bool(np.isfinite(float(value)))
    except (TypeError, ValueError):
        return False


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]], align: str = "") -> list[str]:
    """A Markdown table; ``align`` has one character per column (``l`` or ``r``, default r)."""
    marks = [":---" if (align[i : i + 1] or "r") == "l" else "---:" for i in range(len(headers))]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(marks) + "|"]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return [*lines, ""]


@dataclass
class ReportContext:
    """The inputs of one report and where it goes.

    Attributes
    ----------
    inputs:
        The results folder and the datasets folder.
    figures:
        Folder of the figures (``tmpc figures --out``).
    out:
        Path of the report file; figures are linked relative to its folder.
    """

    inputs: Inputs
    figures: Path
    out: Path
    _frames: dict[str, pd.DataFrame | None] = field(default_factory=dict, repr=False)
    _cards: dict[str, dict[str, Any]] | None = field(default=None, repr=False)

    def csv(self, name: str) -> pd.DataFrame | None:
        """``results/<name>`` (read once), or ``None`` when absent."""
        if name not in self._frames:
            self._frames[name] = self.inputs.csv(name)
        return self._frames[name]

    @property
    def cards(self) -> dict[str, dict[str, Any]]:
        """The dataset cards by robot (read once)."""
        if self._cards is None:
            self._cards = self.inputs.cards()
        return self._cards

    def figure(self, stem: str, caption: str, command: str = "tmpc figures") -> list[str]:
        """The Markdown image of ``figures/<stem>.png``, or a line saying it is missing."""
        path = self.figures / f"{stem}.png"
        if not path.exists():
            return [f"*(figure `{stem}` not drawn yet: run `{command}`)*", ""]
        relative = os.path.relpath(path.resolve(), self.out.parent.resolve())
        return [f"![{caption}]({Path(relative).as_posix()})", ""]

    def missing(self, name: str, command: str) -> list[str]:
        """The sentence of a section whose input is absent."""
        return [
            f"*Not measured yet: `{self.inputs.path(name)}` does not exist (it is written by "
            f"`{command}`). This section fills in when it does.*",
            "",
        ]
