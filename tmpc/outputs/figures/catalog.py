"""What the figure modules share: file stems, the inputs read once, a planned figure.

Each figure module has a ``plan(tables)`` function returning one
:class:`Planned` per figure it can draw (or a note saying why it cannot);
:func:`tmpc.outputs.figures.draw_all` calls every module's ``plan`` in turn.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from tmpc.outputs.schemas import PAPER_FIGURE, PROTOCOL_LABELS, Inputs

__all__ = ["ROBOT_STEMS", "STEMS", "Planned", "Tables", "protocol_label", "stem"]

#: File stem of each figure drawn once (kind → stem).
STEMS: dict[str, str] = {
    "reduction": "fig3_reduction",
    "accuracy": "fig6_accuracy",
    "breakdown": "time_breakdown",
    "latency": "latency",
    "pipeline": "pipeline",
    "step": "step",
}
#: File stem pattern of each figure drawn per robot (``{robot}``, ``{figure}``: the paper's).
ROBOT_STEMS: dict[str, str] = {
    "times": "fig{figure}_times_{robot}",
    "closed_loop": "closed_loop_{robot}",
}


def stem(kind: str, robot: str | None = None) -> str:
    """File stem of a figure: ``kind`` one of :data:`STEMS` or :data:`ROBOT_STEMS` (then
    ``robot`` is required)."""
    if kind in ROBOT_STEMS:
        if robot is None:
            raise ValueError(f"the {kind} figures are per robot: pass robot")
        return ROBOT_STEMS[kind].format(robot=robot, figure=PAPER_FIGURE.get(robot, 0))
    if kind not in STEMS:
        known = ", ".join([*STEMS, *ROBOT_STEMS])
        raise ValueError(f"unknown figure kind {kind!r}; known: {known}")
    return STEMS[kind]


def protocol_label(protocol: str) -> str:
    """``"closed-loop protocol"`` / ``"i.i.d. protocol"`` for titles."""
    return {"closed_loop": "closed-loop protocol", "iid": "i.i.d. protocol"}.get(
        protocol, PROTOCOL_LABELS.get(protocol, protocol)
    )


@dataclass
class Tables:
    """The CSVs of :class:`~tmpc.outputs.schemas.Inputs`, each read at most once.

    Attributes
    ----------
    inputs:
        Where the CSVs, run files and dataset cards are.
    """

    inputs: Inputs
    _read: dict[str, pd.DataFrame | None] = field(default_factory=dict, repr=False)

    def __call__(self, name: str) -> pd.DataFrame | None:
        """``results/<name>`` (``None`` when absent), read on first use."""
        if name not in self._read:
            self._read[name] = self.inputs.csv(name)
        return self._read[name]

    def missing(self, name: str) -> str:
        """``"<path> missing"``, for a note."""
        return f"{self.inputs.path(name)} missing"


@dataclass(frozen=True)
class Planned:
    """One figure a module can draw, or why it cannot.

    Attributes
    ----------
    stem:
        File stem (:func:`stem`); for a skipped figure, a short name of it.
    draw:
        Makes the matplotlib figure; ``None`` when the figure is skipped.
    note:
        Why it is skipped (which input is missing); empty when drawn.
    """

    stem: str
    draw: Callable[[], Any] | None = None
    note: str = ""
