r"""The TransformerMPC pipeline as a diagram (the counterpart of the paper's Fig. 2).

Drawn from code alone (boxes and arrows, no data, no numbers), as
:class:`tmpc.control.loop.TransformerMPC` runs it: θ goes to the two
transformers, :math:`\Pi^c` (which constraint rows are active: the kept rows)
and :math:`\Pi^w` (a warm start :math:`\hat z`); the reduced QP keeps the
predicted rows as inequalities; a backend solves it from the warm start; the
certificate checks the KKT conditions of the **original** QP on every row.
When it holds the answer is returned; when the reduced answer violates only
removed rows they are added back and the reduced QP re-solved (repair);
otherwise the full QP is solved. Every answer returned is certified.
"""

from __future__ import annotations

from typing import Any

from tmpc.outputs.figures.catalog import Planned, Tables, stem
from tmpc.outputs.figures.style import pyplot

__all__ = ["pipeline_figure", "plan"]

#: Face colour of each kind of box.
_FACE = {
    "input": "#f2f2f2",
    "learned": "#ffe0c2",
    "qp": "#d5e5f5",
    "check": "#e6dcf0",
    "accept": "#d6f0d6",
    "fallback": "#eeeeee",
}
#: Box name → (x, y centre in axes fraction, text, kind).
_BOXES: dict[str, tuple[float, float, str, str]] = {
    "theta": (0.06, 0.56, "θ\n(state, reference)", "input"),
    "policy_c": (0.25, 0.80, "transformer $\\Pi^c$\nactive-set classifier\n→ rows to keep",
                 "learned"),
    "policy_w": (0.25, 0.30, "transformer $\\Pi^w$\nwarm start $\\hat z$", "learned"),
    "reduced": (0.45, 0.56, "reduced QP\nkept rows only\n(a relaxation of the full QP)", "qp"),
    "solver": (0.62, 0.56, "QP solver\n(any backend),\nstarted from $\\hat z$", "qp"),
    "certificate": (0.79, 0.56, "certificate\nKKT check of the\noriginal QP, all rows",
                    "check"),
    "accept": (0.95, 0.56, "accept\n$z^*$ certified\noptimal", "accept"),
    "repair": (0.62, 0.12, "repair: add back the\nviolated removed rows", "fallback"),
    "full": (0.95, 0.12, "full QP solve\n(fallback)", "fallback"),
}  # fmt: skip
#: Arrows: (from, to, label, label position, from anchor, to anchor, curvature); anchors in
#: box fractions, label positions in axes fractions.
_ARROWS: tuple[tuple[str, str, str, tuple[float, float], tuple[float, float],
                     tuple[float, float], float], ...] = (
    ("theta", "policy_c", "", (0, 0), (0.8, 1.0), (0.0, 0.5), 0.0),
    ("theta", "policy_w", "", (0, 0), (0.8, 0.0), (0.0, 0.5), 0.0),
    ("theta", "reduced", "q(θ), h(θ)", (0.25, 0.585), (1.0, 0.5), (0.0, 0.5), 0.0),
    ("policy_c", "reduced", "kept rows", (0.40, 0.82), (1.0, 0.5), (0.5, 1.0), -0.25),
    ("policy_w", "solver", "warm start", (0.58, 0.30), (1.0, 0.5), (0.5, 0.0), 0.25),
    ("reduced", "solver", "", (0, 0), (1.0, 0.5), (0.0, 0.5), 0.0),
    ("solver", "certificate", "", (0, 0), (1.0, 0.5), (0.0, 0.5), 0.0),
    ("certificate", "accept", "holds", (0.875, 0.585), (1.0, 0.5), (0.0, 0.5), 0.0),
    ("certificate", "repair", "fails, only removed\nrows violated", (0.70, 0.30), (0.3, 0.0),
     (1.0, 0.5), -0.3),
    ("repair", "reduced", "re-solve", (0.505, 0.185), (0.0, 0.5), (0.5, 0.0), -0.3),
    ("certificate", "full", "fails\notherwise", (0.875, 0.30), (0.7, 0.0), (0.0, 0.5), 0.3),
    ("full", "accept", "certified", (0.975, 0.34), (0.5, 1.0), (0.5, 0.0), 0.0),
)  # fmt: skip


def _boxes(axis: Any) -> dict[str, Any]:
    """The text boxes of :data:`_BOXES`, by name."""
    drawn = {}
    for name, (x, y, text, kind) in _BOXES.items():
        drawn[name] = axis.text(
            x, y, text, ha="center", va="center", fontsize=9, transform=axis.transAxes,
            bbox={"boxstyle": "round,pad=0.6", "facecolor": _FACE[kind],
                  "edgecolor": "0.3", "linewidth": 1.0},
        )  # fmt: skip
    return drawn


def pipeline_figure() -> Any:
    """The diagram of the module docstring."""
    plt = pyplot()
    figure, axis = plt.subplots(figsize=(14, 5.2))
    axis.set_axis_off()
    boxes = _boxes(axis)
    figure.canvas.draw()  # box extents are known only once drawn
    for source, target, label, where, start, end, bend in _ARROWS:
        fallback = _BOXES[target][3] == "fallback" or _BOXES[source][3] == "fallback"
        colour = "0.45" if fallback else "0.15"
        axis.annotate(
            "", xy=end, xycoords=boxes[target], xytext=start, textcoords=boxes[source],
            arrowprops={"arrowstyle": "-|>", "color": colour, "linewidth": 1.4,
                        "linestyle": "--" if fallback else "-", "shrinkA": 2, "shrinkB": 2,
                        "connectionstyle": f"arc3,rad={bend}"},
        )  # fmt: skip
        if label:
            axis.text(*where, label, ha="center", va="center", fontsize=7.5, color=colour,
                      transform=axis.transAxes, style="italic")  # fmt: skip
    axis.set_title(
        "TransformerMPC: predict, reduce, solve, certify; repair or solve the full QP when the "
        "certificate fails (every answer returned is certified)",
        fontsize=10,
    )
    learned = plt.Rectangle((0, 0), 1, 1, facecolor=_FACE["learned"], edgecolor="0.3")
    solver = plt.Rectangle((0, 0), 1, 1, facecolor=_FACE["qp"], edgecolor="0.3")
    axis.legend([learned, solver], ["learned (offline-trained)", "optimisation"],
                loc="lower left", fontsize=8, frameon=False)  # fmt: skip
    return figure


def plan(tables: Tables) -> list[Planned]:
    """The diagram needs no input: always drawn."""
    del tables
    return [Planned(stem("pipeline"), pipeline_figure)]
