"""``tmpc bench closedloop``'s CSVs: row counts per step and the signals table.

The trained pipeline is replaced by a stand-in that solves the full QP and
reports it as a reduced answer keeping every other row, so the test needs no
model and checks only what the benchmark writes.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from tmpc.control.loop import TransformerMPC
from tmpc.experiments.closed_loop import (
    SIGNAL_COLUMNS,
    ClosedLoopSettings,
    run_closed_loop,
    signal_table,
)
from tmpc.robots import load
from tmpc.solvers import solve


class _StandIn:
    """What the benchmark reads of a :class:`TransformerMPC`: ``robot`` and ``solve``."""

    def __init__(self, robot: object) -> None:
        self.robot = robot

    def solve(self, theta: np.ndarray) -> SimpleNamespace:
        solution = solve(self.robot.qp.instantiate(theta), "daqp")  # type: ignore[attr-defined]
        m = len(solution.certificate.slack)
        kept = np.arange(m) % 2 == 0
        return SimpleNamespace(
            x=solution.x, certificate=solution.certificate, predicted=kept, kept=kept,
            path="reduced",
        )  # fmt: skip


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("closed_loop")
    patch = pytest.MonkeyPatch()
    patch.setattr(TransformerMPC, "load", classmethod(lambda cls, *a, **k: _StandIn(load("upkie"))))
    try:
        run_closed_loop(ClosedLoopSettings(robots=("upkie",), episodes=2, steps=6, out=out))
    finally:
        patch.undo()
    return out


def test_rows_per_step_are_written(written: Path) -> None:
    frame = pd.read_csv(written / "closed_loop.csv")
    assert len(frame) == 2 * 2 * 6
    for column in ("state_3", "input_0", "path", "rows", "active_rows", "rows_kept"):
        assert column in frame.columns
    assert set(frame["rows"]) == {100}
    full, tmpc = (frame[frame["controller"] == c].reset_index() for c in ("full", "tmpc"))
    # The same optimum, hence the same active rows; the full MPC keeps every row.
    assert list(full["active_rows"]) == list(tmpc["active_rows"])
    assert (full["active_rows"] > 0).any()
    assert set(full["rows_kept"]) == {100} and set(tmpc["rows_kept"]) == {50}
    assert set(tmpc["rows_predicted"]) == {50} and set(full["path"]) == {"full"}


def test_signals_name_every_column(written: Path) -> None:
    signals = pd.read_csv(written / "closed_loop_signals.csv")
    assert tuple(signals.columns) == SIGNAL_COLUMNS
    table = signals.set_index("column")
    assert list(table.index) == ["state_0", "state_1", "state_2", "state_3", "input_0"]
    assert table.loc["state_1", "name"] == "pitch" and table.loc["state_1", "unit"] == "rad"
    assert (table.loc["input_0", "lower"], table.loc["input_0", "upper"]) == (-10.0, 10.0)
    frame = pd.read_csv(written / "closed_loop.csv")
    assert set(table.index) == {c for c in frame.columns if c.startswith(("state_", "input_"))}


def test_crazyflie_signals_match_its_simulator() -> None:
    robot = load("crazyflie")
    table = signal_table("crazyflie", robot)
    assert len(robot.state_signals()) == robot.initial_states(1, 0).shape[1] == 13
    assert list(table["name"])[:7] == ["x", "y", "z", "qw", "qx", "qy", "qz"]
    motors = table[table["column"].str.startswith("input_")]
    assert list(motors["unit"]) == ["-"] * 4
    assert set(motors["lower"]) == {0.0} and set(motors["upper"]) == {1.0}
