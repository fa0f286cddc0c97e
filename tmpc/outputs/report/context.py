"""What every report section reads, and the Markdown helpers they share.

:class:`ReportContext` holds the inputs (:class:`tmpc.outputs.schemas.Inputs`),
caches the CSVs it has read, and knows where the figures are relative to the
report so that they are embedded by relative path. The formatting helpers
write numbers in one style everywhere (the tests parse them back):

* times in milliseconds, four significant digits (``0.1234``);
* speedups as ``3.11×`` (two decimals);
* fractions as percentages with one decimal (``93.6 %``).

``sweep.csv``, ``speedups.csv`` and ``accuracy.csv`` hold both protocols
(:data:`tmpc.outputs.schemas.PROTOCOL_LABELS`): :meth:`ReportContext.frame`
returns one protocol's rows, :attr:`ReportContext.headline` names the
protocol compared with the paper (``closed_loop`` when measured) and
:meth:`ReportContext.protocols` lists those measured, headline first. Paths
written into the report are portable (:func:`tmpc.provenance.portable_path`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.schemas import HEADLINE_PROTOCOL, PROTOCOL_LABELS, Inputs, ordered, with_protocol
from tmpc.provenance import package_versions, portable_path

__all__ = [
    "SMOKE_CONFIG",
    "SMOKE_NOTE",
    "ReportContext",
    "certified",
    "ms",
    "number",
    "pct",
    "table",
    "times",
]

#: The CSVs with a ``protocol`` column.
PROTOCOL_CSVS = ("speedups.csv", "accuracy.csv", "sweep.csv")
#: The config of ``./reproduce.sh --smoke`` (``reproduce_time.json`` ``"mode": "smoke"``).
SMOKE_CONFIG = "configs/smoke.yaml"
#: What a smoke run's numbers are, beside each headline number of its report.
SMOKE_NOTE = "smoke run: tiny datasets and models, numbers not meaningful"
#: Protocol names in running text.
_SHORT_NAMES = {"closed_loop": "closed loop", "iid": "i.i.d."}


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
    installed:
        Package → installed version, compared with the versions recorded in the
        results (default: :func:`tmpc.provenance.package_versions`, read when needed).
    """

    inputs: Inputs
    figures: Path
    out: Path
    installed: Mapping[str, str] | None = None
    _frames: dict[str, pd.DataFrame | None] = field(default_factory=dict, repr=False)
    _cards: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict, repr=False)

    def csv(self, name: str) -> pd.DataFrame | None:
        """``results/<name>`` (read once), or ``None`` when absent; the CSVs of
        :data:`PROTOCOL_CSVS` always with a ``protocol`` column."""
        if name not in self._frames:
            frame = self.inputs.csv(name)
            if frame is not None and name in PROTOCOL_CSVS:
                frame = with_protocol(frame)
            self._frames[name] = frame
        return self._frames[name]

    def frame(self, name: str, protocol: str) -> pd.DataFrame | None:
        """The rows of ``protocol`` in ``results/<name>``; ``None`` when there are none."""
        frame = self.csv(name)
        if frame is None:
            return None
        rows = frame[frame["protocol"] == protocol]
        return rows if len(rows) else None

    def protocols(self, name: str | None = None) -> list[str]:
        """Protocols measured in ``name`` (default: in any of :data:`PROTOCOL_CSVS`),
        headline first."""
        names = PROTOCOL_CSVS if name is None else (name,)
        found = [p for n in names if (f := self.csv(n)) is not None for p in f["protocol"]]
        return ordered(found, dict.fromkeys((self.headline, *PROTOCOL_LABELS)))

    @property
    def headline(self) -> str:
        """The protocol compared with the paper: ``closed_loop`` when any CSV has it,
        else the first one measured."""
        found = [p for n in PROTOCOL_CSVS if (f := self.csv(n)) is not None for p in f["protocol"]]
        present = ordered(found, tuple(PROTOCOL_LABELS))
        return HEADLINE_PROTOCOL if HEADLINE_PROTOCOL in present or not present else present[0]

    @property
    def smoke(self) -> bool:
        """Whether the results come from the smoke run (``reproduce_time.json``'s mode)."""
        timing = self.inputs.json("reproduce_time.json") or {}
        return timing.get("mode") == "smoke"

    def smoke_mark(self) -> str:
        """``**(smoke run: …)** `` (:data:`SMOKE_NOTE`) to lead a paragraph of headline
        numbers on a smoke run; empty otherwise."""
        return f"**({SMOKE_NOTE})** " if self.smoke else ""

    def installed_versions(self) -> Mapping[str, str]:
        """:attr:`installed`, or the versions installed here."""
        if self.installed is None:
            self.installed = package_versions()
        return self.installed

    def name(self, protocol: str) -> str:
        """``protocol`` in running text: ``closed-loop``, ``i.i.d.``."""
        return _SHORT_NAMES.get(protocol, protocol).replace(" ", "-")

    def label(self, protocol: str, long: bool = False) -> str:
        """``protocol`` for a heading: its name and its role (``long``: and what it is)."""
        role = "the paper's protocol" if protocol == HEADLINE_PROTOCOL else "generalisation"
        if long:
            return f"{PROTOCOL_LABELS.get(protocol, protocol)}, {role}"
        return f"{_SHORT_NAMES.get(protocol, protocol)} ({role})"

    def cards_of(self, protocol: str) -> dict[str, dict[str, Any]]:
        """The dataset cards of ``protocol`` by robot (read once); cards written before
        the protocols (``<data>/<robot>``) count as ``iid``."""
        if protocol not in self._cards:
            cards = self.inputs.cards(protocol=protocol)
            if not cards and protocol == "iid":
                cards = self.inputs.cards()
            self._cards[protocol] = cards
        return self._cards[protocol]

    @property
    def cards(self) -> dict[str, dict[str, Any]]:
        """The dataset cards of the headline protocol by robot."""
        return self.cards_of(self.headline)

    def shown(self, path: Path) -> str:
        """``path`` as the report writes it: never absolute (``portable_path``)."""
        return portable_path(path)

    def figure(self, stem: str, caption: str, command: str = "tmpc figures") -> list[str]:
        """The Markdown image of ``figures/<stem>.png``, or a line saying it is missing."""
        path = self.figures / f"{stem}.png"
        if not path.exists():
            return [f"*(figure `{stem}` not drawn yet: run `{command}`)*", ""]
        relative = os.path.relpath(path.resolve(), self.out.parent.resolve())
        return [f"![{caption}]({Path(relative).as_posix()})", ""]

    def figure_of(self, kind: str, caption: str, robot: str | None = None) -> list[str]:
        """:meth:`figure` of the figure kind ``kind`` (:func:`tmpc.outputs.figures.stem`);
        nothing when this tmpc draws no such figure."""
        from tmpc.outputs.figures import stem

        try:
            name = stem(kind, robot) if robot is not None else stem(kind)
        except ValueError:
            return []
        return self.figure(name, caption)

    def missing(self, name: str, command: str) -> list[str]:
        """The sentence of a section whose input is absent."""
        return [
            f"*Not measured yet: `{self.shown(self.inputs.results)}/{name}` does not exist (it is "
            "written by "
            f"`{command}`). This section fills in when it does.*",
            "",
        ]
