"""``tmpc figures`` on two-protocol CSVs (closed_loop + iid) and on CSVs without ``protocol``.

The synthetic inputs come from :mod:`results_fixtures`: the closed-loop rows
and the i.i.d. rows differ (instance counts, times, accuracies), so a figure
that read the wrong protocol shows it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from results_fixtures import accuracy_rows, closed_loop_frame, sweep_frame, write_results

from tmpc.experiments.speedups import speedup_table
from tmpc.outputs.figures import Inputs, draw_all
from tmpc.outputs.figures.latency import latency_figure, percentiles
from tmpc.outputs.figures.learning import accuracy_figure, reduction_values
from tmpc.outputs.figures.solve_times import timing_figure
from tmpc.outputs.figures.style import pyplot
from tmpc.outputs.figures.trajectories import channels, closed_loop_figure
from tmpc.outputs.schemas import headline, with_protocol


def two_protocol_sweep() -> pd.DataFrame:
    """Closed loop: 6 instances per block; i.i.d.: 4 instances, every time tripled."""
    closed = sweep_frame(instances=6).assign(protocol="closed_loop")
    iid = sweep_frame(instances=4, seed=1).assign(protocol="iid")
    iid["time"] *= 3.0
    return pd.concat([closed, iid], ignore_index=True)


def two_protocol_accuracy() -> pd.DataFrame:
    """The fixture's rows for both protocols (i.i.d. accuracies halved), with the new columns
    and ``previous_shifted`` on closed loop only."""
    rows = pd.DataFrame(accuracy_rows())
    closed = rows.assign(protocol="closed_loop", exact_accuracy_nonempty=0.3, share_nonempty=0.2)
    shifted = closed[closed["model"] == "all_inactive"].assign(model="previous_shifted")
    iid = rows.assign(protocol="iid", exact_accuracy_nonempty=0.1, share_nonempty=0.7)
    iid["exact_accuracy"] *= 0.5
    frame = pd.concat([closed, shifted, iid], ignore_index=True)
    return frame[["protocol", *(c for c in frame.columns if c != "protocol")]]


def signals_frame() -> pd.DataFrame:
    """``closed_loop_signals.csv`` for upkie's columns in the fixture (3 states, 1 input)."""
    rows = [
        ("upkie", "state_0", "ground_position", "m", -np.inf, np.inf),
        ("upkie", "state_1", "pitch", "rad", -np.inf, np.inf),
        ("upkie", "state_2", "ground_velocity", "m/s", -np.inf, np.inf),
        ("upkie", "input_0", "ground_accel", "m/s²", -10.0, 10.0),
    ]
    return pd.DataFrame(rows, columns=["robot", "column", "name", "unit", "lower", "upper"])


def with_counts(frame: pd.DataFrame) -> pd.DataFrame:
    """The closed-loop fixture with the row counts ``tmpc bench closedloop`` now writes."""
    active = np.where(frame["step"] < 3, 2, 0)
    kept = np.where(frame["controller"] == "tmpc", 9, 100)
    return frame.assign(rows=100, active_rows=active, rows_predicted=kept, rows_kept=kept)


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = write_results(tmp_path_factory.mktemp("protocols") / "results")
    sweep = two_protocol_sweep()
    sweep.to_csv(folder / "sweep.csv", index=False)
    speedup_table(sweep).to_csv(folder / "speedups.csv", index=False)
    two_protocol_accuracy().to_csv(folder / "accuracy.csv", index=False)
    with_counts(closed_loop_frame()).to_csv(folder / "closed_loop.csv", index=False)
    signals_frame().to_csv(folder / "closed_loop_signals.csv", index=False)
    return folder


def test_every_figure_is_drawn_from_two_protocol_csvs(results: Path, tmp_path: Path) -> None:
    drawn = draw_all(Inputs(results, tmp_path / "data"), tmp_path / "figures")
    stems = {p.stem for p in drawn.paths}
    assert {"fig1_times_upkie", "fig5_times_atlas", "fig6_accuracy", "latency"} <= stems
    assert {"time_breakdown", "closed_loop_upkie", "pipeline", "fig3_reduction"} <= stems
    # Only the figures of inputs this fixture does not write (another figure module) are noted.
    assert [n for n in drawn.notes if "skipped" in n and "step.csv" not in n] == []


def test_timing_figure_reads_the_closed_loop_rows(results: Path) -> None:
    speedups = pd.read_csv(results / "speedups.csv")
    figure = timing_figure(speedups, "upkie")
    accounting, end_to_end = figure.axes
    assert "closed-loop protocol" in figure._suptitle.get_text()
    assert "mean over 6 test problems" in figure._suptitle.get_text()
    closed = speedups[(speedups["protocol"] == "closed_loop") & (speedups["robot"] == "upkie")]
    full = next(b for b in end_to_end.containers if b.get_label().startswith("full MPC"))
    heights = [bar.get_height() for bar in full]
    assert heights == pytest.approx(1e3 * closed["mean_full"].to_numpy())
    # At most four bar series per panel, and the speedups under the solver names.
    assert all(len(axis.containers) <= 4 for axis in (accounting, end_to_end))
    ticks = [t.get_text() for t in end_to_end.get_xticklabels()]
    assert ticks[0].startswith("cvxopt\ntmpc ") and "oracle" in ticks[0]
    assert "paper " in accounting.get_xticklabels()[0].get_text()
    pyplot().close(figure)


def test_timing_figure_writes_the_accounting_ceilings(results: Path) -> None:
    from tmpc.experiments.accounting import COLUMNS

    rows = [
        dict.fromkeys(COLUMNS, 0.0)
        | {"protocol": protocol, "robot": "upkie", "solver": solver, "form": form,
           "available": form == "condensed" or solver == "daqp", "reason": "",
           "speedup_ceiling": ceiling if protocol == "closed_loop" else 99.0}
        for protocol in ("closed_loop", "iid")
        for solver in ("cvxopt", "daqp")
        for form, ceiling in (("condensed", 2.5), ("sparse", 1.25))
    ]  # fmt: skip
    accounting = pd.DataFrame(rows, columns=list(COLUMNS))
    figure = timing_figure(pd.read_csv(results / "speedups.csv"), "upkie", accounting)
    ticks = [t.get_text() for t in figure.axes[0].get_xticklabels()]
    assert "oracle cond. 2.50×" in ticks[0] and "sparse" not in ticks[0]  # not available
    assert "oracle sparse 1.25×" in ticks[1] and "99" not in ticks[1]
    assert "oracle" not in ticks[2]  # no accounting row for ecos
    pyplot().close(figure)


def test_accuracy_figure_shows_both_protocols_and_the_baselines() -> None:
    accuracy = two_protocol_accuracy()
    figure = accuracy_figure(accuracy)
    axes = np.array(figure.axes).reshape(2, 3)
    titles = [axis.get_title() for axis in axes[:, 0]]
    assert "closed loop" in titles[0] and "i.i.d." in titles[1]
    labels = [t.get_text() for t in figure.legends[0].get_texts()]
    assert {"Transformer", "all inactive", "most frequent set", "previous step, shifted"} <= set(
        labels
    )
    # (c): reduction at the coverage threshold, not coverage.
    rows = accuracy[(accuracy["protocol"] == "closed_loop") & (accuracy["robot"] == "upkie")]
    expected = rows[(rows["model"] == "transformer") & (rows["threshold_kind"] == "coverage")]
    first_bar = axes[0, 2].containers[0][0]
    assert first_bar.get_height() == pytest.approx(100 * expected["reduction"].iloc[0])
    # (b): accuracy on non-empty instances, per protocol.
    assert axes[1, 1].containers[0][0].get_height() == pytest.approx(10.0)
    # The paper's diamonds only on the headline protocol's row.
    assert any(line.get_label() == "_paper" for line in axes[0, 0].get_lines())
    assert not any(line.get_label() == "_paper" for line in axes[1, 0].get_lines())
    pyplot().close(figure)


def test_reduction_values_read_one_protocol() -> None:
    accuracy = two_protocol_accuracy()
    accuracy.loc[accuracy["protocol"] == "iid", "reduction"] = 0.5
    speedups = speedup_table(two_protocol_sweep())
    headline_values = reduction_values(accuracy, speedups, {}).set_index("robot")
    assert headline_values.loc["upkie", "predicted"] == pytest.approx(88.0)  # closed loop
    iid = reduction_values(accuracy, speedups, {}, "iid").set_index("robot")
    assert iid.loc["upkie", "predicted"] == pytest.approx(50.0)
    assert iid.loc["upkie", "sweep"] == pytest.approx(91.0)


def test_csvs_without_a_protocol_column_count_as_iid(tmp_path: Path) -> None:
    sweep = sweep_frame()
    assert "protocol" not in sweep.columns
    rows, protocol = headline(sweep)
    assert protocol == "iid" and len(rows) == len(sweep)
    speedups = speedup_table(sweep).drop(columns=["protocol"])
    figure = timing_figure(speedups, "atlas")
    assert "i.i.d. protocol" in figure._suptitle.get_text()
    pyplot().close(figure)
    legacy = pd.DataFrame(accuracy_rows())
    assert "protocol" not in legacy.columns
    figure = accuracy_figure(legacy)
    assert len(figure.axes) == 2  # (a) and (c): no non-empty accuracies in the old CSV
    pyplot().close(figure)
    results = tmp_path / "results"
    results.mkdir()
    sweep.to_csv(results / "sweep.csv", index=False)
    speedups.to_csv(results / "speedups.csv", index=False)
    legacy.to_csv(results / "accuracy.csv", index=False)
    drawn = draw_all(Inputs(results, tmp_path / "data"), tmp_path / "figures")
    assert {"fig1_times_upkie", "fig6_accuracy", "latency", "time_breakdown"} <= {
        p.stem for p in drawn.paths
    }


def test_latency_percentiles_are_those_of_the_closed_loop_instances() -> None:
    sweep = two_protocol_sweep()
    table = percentiles(sweep).set_index(["robot", "solver", "method"])
    closed = sweep[(sweep["protocol"] == "closed_loop") & (sweep["robot"] == "crazyflie")]
    times = closed[(closed["solver"] == "daqp") & (closed["method"] == "tmpc")]["time"]
    row = table.loc[("crazyflie", "daqp", "tmpc")]
    assert row["p50"] == pytest.approx(times.quantile(0.5))
    assert row["p99"] == pytest.approx(times.quantile(0.99))
    assert row["n"] == 6
    assert set(table.index.get_level_values("method")) == {"full", "tmpc", "kkt", "kkt_hot"}
    figure = latency_figure(sweep)
    assert [axis.get_ylabel() for axis in figure.axes] == ["time per QP [µs] (log)"] * 3
    pyplot().close(figure)


def test_closed_loop_figure_names_states_inputs_and_rows() -> None:
    frame = with_counts(closed_loop_frame())
    figure = closed_loop_figure(frame, "upkie", signals_frame())
    labels = [axis.get_ylabel() for axis in figure.axes]
    assert "ground_position [m]" in labels and "pitch [rad]" in labels
    assert "ground_accel [m/s²]" in labels
    accel = figure.axes[labels.index("ground_accel [m/s²]")]
    assert {line.get_ydata()[0] for line in accel.get_lines()} >= {-10.0, 10.0}
    assert "constraint rows" in labels
    pyplot().close(figure)
    # Without the signals file the CSV's column names are kept.
    figure = closed_loop_figure(closed_loop_frame(), "upkie")
    assert "state_0 [simulator units]" in [axis.get_ylabel() for axis in figure.axes]
    pyplot().close(figure)


def test_channels_of_one_robot() -> None:
    known = channels(signals_frame(), "upkie")
    assert known["input_0"].label == "ground_accel [m/s²]"
    assert (known["input_0"].lower, known["input_0"].upper) == (-10.0, 10.0)
    assert channels(signals_frame(), "atlas") == {} and channels(None, "upkie") == {}


def test_with_protocol_keeps_an_existing_column() -> None:
    frame = pd.DataFrame({"protocol": ["closed_loop", "iid"], "x": [1, 2]})
    assert list(with_protocol(frame)["protocol"]) == ["closed_loop", "iid"]
    rows, protocol = headline(frame)
    assert protocol == "closed_loop" and list(rows["x"]) == [1]


def test_nmpc_right_panel_merges_equal_lines_into_one_legend_entry(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import matplotlib.pyplot as plt
    from results_fixtures import nmpc_frame

    from tmpc.experiments.nmpc import plot

    closed: list[object] = []
    monkeypatch.setattr(plt, "close", closed.append)
    plot(nmpc_frame(), tmp_path)
    right = closed[0].axes[1]  # type: ignore[attr-defined]
    labels = [t.get_text() for t in right.get_legend().get_texts()]
    # learned and learned+lse keep 4 obstacles at every K in the fixture: one line.
    assert labels == ["full", "learned = learned+lse", "active at the full optimum"]
