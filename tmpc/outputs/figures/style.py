"""Shared look of the figures: colours per method, the paper's hatching, saving as PNG + PDF.

matplotlib is imported with the non-interactive Agg backend inside
:func:`pyplot` (except in a Jupyter kernel), so drawing never needs a display.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

__all__ = [
    "COLOURS",
    "DPI",
    "PAPER_HATCH",
    "PAPER_STYLE",
    "label_bars",
    "legend_outside",
    "pyplot",
    "save",
]

#: Resolution of the PNG files (dots per inch).
DPI = 150
#: Colour of each method (and of the paper's bars, which are also hatched).
COLOURS: dict[str, str] = {
    "full": "#7f7f7f",
    "full_warm": "#bcbd22",
    "full_hot": "#17becf",
    "tmpc_paper": "#1f77b4",
    "tmpc": "#ff7f0e",
    "oracle": "#2ca02c",
    "kkt": "#9467bd",
    "kkt_hot": "#e377c2",
    "paper": "#d62728",
    "ideal": "#8c564b",
}
#: Hatching that marks the paper's values.
PAPER_HATCH = "////"
#: Keyword arguments of ``Axes.bar`` for a bar that shows one of the paper's numbers.
PAPER_STYLE: dict[str, Any] = {
    "hatch": PAPER_HATCH,
    "edgecolor": COLOURS["paper"],
    "linewidth": 0.8,
    "fill": False,
}


def pyplot() -> Any:
    """``matplotlib.pyplot``, on the Agg backend unless running inside a Jupyter kernel.

    In a notebook the kernel's inline backend is kept, so that a figure
    function's result is displayed.
    """
    import matplotlib

    if "ipykernel" not in sys.modules:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(figure: Any, out: Path, stem: str) -> list[Path]:
    """Write ``figure`` as ``out/<stem>.png`` (at :data:`DPI`) and ``.pdf``; close it."""
    plt = pyplot()
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    try:
        for path in paths:
            figure.savefig(path, dpi=DPI, bbox_inches="tight")
    finally:
        plt.close(figure)
    return paths


def label_bars(axis: Any, bars: Any, labels: list[str], fontsize: float = 6.5) -> None:
    """Write ``labels`` above ``bars`` (skipping empty labels), rotated to fit narrow bars."""
    for bar, text in zip(bars, labels, strict=True):
        if not text:
            continue
        axis.annotate(
            text,
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            xytext=(0, 2),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=fontsize,
            rotation=90,
        )


def legend_outside(axis: Any, fontsize: float = 7.5, **options: Any) -> Any:
    """The legend of ``axis`` to the right of its data area (never on top of the data)."""
    return axis.legend(
        loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=fontsize,
        **options,
    )  # fmt: skip
