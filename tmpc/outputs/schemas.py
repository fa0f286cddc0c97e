"""What the figures and the report read: the results CSVs, ``run.json`` files, dataset cards.

Every input is optional. :class:`Inputs` returns ``None`` for a file that does
not exist (the caller then skips its figure or says so in the report) and
raises :class:`~tmpc.errors.DataNotFoundError` only for a file that exists but
cannot be read or lacks the columns its writer always puts there.

The files (all written by tmpc commands, never by hand):

==========================  ===========================================================
``sweep.csv``               ``tmpc bench sweep`` (:mod:`tmpc.experiments.sweep`)
``speedups.csv``            ``tmpc bench sweep`` (:mod:`tmpc.experiments.speedups`)
``accounting.csv``          ``tmpc bench accounting`` (:mod:`tmpc.experiments.accounting`)
``closed_loop.csv``         ``tmpc bench closedloop`` (:mod:`tmpc.experiments.closed_loop`)
``closed_loop_signals.csv`` ``tmpc bench closedloop``: name, unit, bounds of its columns
``accuracy.csv``            ``tmpc train`` (:mod:`tmpc.learn.metrics`)
``inference.csv``           ``tmpc bench inference``
``solvers.csv``             ``tmpc bench solvers``
``nmpc.csv``                ``tmpc bench nmpc`` (:mod:`tmpc.experiments.nmpc`)
``reproduce_time.json``     ``./reproduce.sh`` (``{"seconds": ..., "mode": ...}``)
``<data>/<robot>/card.json``  ``tmpc data`` (:mod:`tmpc.datasets.card`)
==========================  ===========================================================

``sweep.csv``, ``speedups.csv`` and ``accuracy.csv`` have a first column
``protocol`` (:data:`PROTOCOL_LABELS`); :func:`with_protocol` counts a CSV
written without it as ``iid``, and :func:`headline` picks the rows of the
headline protocol (``closed_loop``, the paper's).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from tmpc.errors import DataNotFoundError

__all__ = [
    "HEADLINE_PROTOCOL",
    "MODELS",
    "NAIVE_MODELS",
    "PAPER_FIGURE",
    "PROTOCOL_LABELS",
    "REQUIRED_COLUMNS",
    "ROBOTS",
    "ROBOT_LABELS",
    "SOLVERS",
    "Inputs",
    "headline",
    "ordered",
    "with_protocol",
]

#: The paper's robots, in its order.
ROBOTS: tuple[str, ...] = ("upkie", "crazyflie", "atlas")
#: Display names (the paper's names in brackets).
ROBOT_LABELS: dict[str, str] = {
    "upkie": "Upkie (wheeled biped)",
    "crazyflie": "Crazyflie (quadrotor)",
    "atlas": "Atlas (humanoid)",
}
#: The paper's figure with each robot's timings.
PAPER_FIGURE: dict[str, int] = {"upkie": 1, "crazyflie": 4, "atlas": 5}
#: The paper's seven solvers, in its order.
SOLVERS: tuple[str, ...] = ("cvxopt", "daqp", "ecos", "highs", "piqp", "proxqp", "qpoases")
#: The six learned models of the paper's Fig. 6, in its order, with display names.
MODELS: dict[str, str] = {
    "transformer": "Transformer",
    "mlp": "MLP",
    "rf": "Random forest",
    "gb": "Gradient boosting",
    "svm": "SVM",
    "lr": "Logistic regression",
}
#: The naive predictors trained beside them (not in the paper).
NAIVE_MODELS: dict[str, str] = {
    "all_inactive": "all inactive",
    "most_frequent": "most frequent set",
    "previous_shifted": "previous step, shifted",
}
#: The data protocols (``tmpc.datasets.spec.PROTOCOLS``), headline first, with display names.
PROTOCOL_LABELS: dict[str, str] = {
    "closed_loop": "closed loop (θ along MPC episodes)",
    "iid": "i.i.d. (θ from the robot's box)",
}
#: The protocol the headline figures and tables show (the paper's).
HEADLINE_PROTOCOL = "closed_loop"
#: Protocol of the rows of a CSV written before CSVs had a ``protocol`` column.
_LEGACY_PROTOCOL = "iid"

#: Columns each CSV always has (its writer's contract); a file without them is rejected.
REQUIRED_COLUMNS: dict[str, tuple[str, ...]] = {
    "sweep.csv": ("robot", "solver", "method", "instance", "time", "certified"),
    "speedups.csv": ("robot", "solver", "mean_full", "mean_tmpc"),
    "accounting.csv": ("robot", "solver", "form", "available", "speedup_ceiling"),
    "closed_loop.csv": ("robot", "episode", "controller", "step", "solve_time"),
    "closed_loop_signals.csv": ("robot", "column", "name", "unit", "lower", "upper"),
    "accuracy.csv": ("robot", "model", "threshold_kind", "exact_accuracy", "coverage"),
    "nmpc.csv": ("obstacles", "method", "device", "seconds_total", "success"),
    "inference.csv": ("robot",),
    "solvers.csv": ("solver",),
}


@dataclass(frozen=True)
class Inputs:
    """The results folder and the datasets folder the figures and the report read.

    Attributes
    ----------
    results:
        Folder with the CSVs and the ``*_run/run.json`` provenance files.
    data:
        Folder with one dataset folder per robot (for the dataset cards).
    """

    results: Path
    data: Path = Path("datasets")

    def path(self, name: str) -> Path:
        """``results/<name>``."""
        return self.results / name

    def csv(self, name: str) -> pd.DataFrame | None:
        """The CSV ``results/<name>``, or ``None`` when it does not exist (or is empty)."""
        path = self.path(name)
        if not path.exists():
            return None
        try:
            frame = pd.read_csv(path, low_memory=False)
        except pd.errors.EmptyDataError:
            return None
        except (OSError, pd.errors.ParserError, UnicodeDecodeError) as error:
            raise DataNotFoundError(
                f"{path} cannot be read as a CSV ({error}); regenerate it with the command "
                "that writes it (see tmpc.outputs.schemas)"
            ) from error
        missing = [c for c in REQUIRED_COLUMNS.get(name, ()) if c not in frame.columns]
        if missing:
            raise DataNotFoundError(
                f"{path} lacks the column(s) {', '.join(missing)}; it was written by another "
                "version of tmpc: regenerate it"
            )
        return frame if len(frame) else None

    def json(self, name: str) -> dict[str, Any] | None:
        """The JSON file ``results/<name>``, or ``None`` when absent."""
        return _read_json(self.path(name))

    def run_info(self, *folders: str) -> dict[str, Any] | None:
        """The first ``results/<folder>/run.json`` that exists among ``folders``."""
        for folder in folders:
            info = _read_json(self.results / folder / "run.json")
            if info is not None:
                return info
        return None

    def cards(
        self, robots: Iterable[str] = ROBOTS, protocol: str | None = None
    ) -> dict[str, dict[str, Any]]:
        """Dataset cards by robot: ``<data>/<robot>/card.json``, else the committed copy
        ``<results>/datasets/<robot>.json`` (``tmpc data --card-copy``).

        With ``protocol``, those of its datasets: ``<data>/<protocol>/<robot>/card.json``,
        else ``<results>/datasets/<protocol>/<robot>.json``.
        """
        data, copies = self.data, self.results / "datasets"
        if protocol is not None:
            data, copies = data / protocol, copies / protocol
        cards = {}
        for robot in robots:
            card = _read_json(data / robot / "card.json")
            if card is None:
                card = _read_json(copies / f"{robot}.json")
            if card is not None:
                cards[robot] = card
        return cards


def _read_json(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        content = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise DataNotFoundError(
            f"{path} is not valid JSON ({error}); regenerate it with the command that writes it"
        ) from error
    if not isinstance(content, dict):
        raise DataNotFoundError(f"{path} holds a {type(content).__name__}, not a JSON object")
    return content


def with_protocol(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with a ``protocol`` column: a CSV without one counts as ``iid``."""
    if "protocol" in frame.columns:
        return frame.assign(protocol=frame["protocol"].astype(str))
    return frame.assign(protocol=_LEGACY_PROTOCOL)


def headline(frame: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """The rows of the headline protocol and its name.

    ``closed_loop`` when the CSV has such rows, else the first protocol present
    (``iid`` for a CSV without a ``protocol`` column).
    """
    frame = with_protocol(frame)
    present = ordered(frame["protocol"], tuple(PROTOCOL_LABELS))
    protocol = present[0] if present else HEADLINE_PROTOCOL
    return frame[frame["protocol"] == protocol], protocol


def ordered(values: Iterable[Any], order: Iterable[str]) -> list[str]:
    """``values`` (as strings, without repetition) sorted by ``order``, unknown ones last."""
    present = list(dict.fromkeys(str(v) for v in values))
    known = [name for name in order if name in present]
    return known + sorted(name for name in present if name not in known)
