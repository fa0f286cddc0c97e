"""``tmpc figures``: every figure from small synthetic CSVs; missing inputs skipped with a note."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from results_fixtures import closed_loop_frame, write_results

from tmpc.cli.main import main
from tmpc.errors import DataNotFoundError
from tmpc.outputs.figures import Inputs, draw_all, stem
from tmpc.outputs.figures.learning import reduction_values
from tmpc.outputs.figures.solve_times import speedup_label
from tmpc.outputs.figures.trajectories import moving_states

EXPECTED = [
    "fig1_times_upkie",
    "fig4_times_crazyflie",
    "fig5_times_atlas",
    "fig3_reduction",
    "fig6_accuracy",
    "closed_loop_upkie",
    "closed_loop_crazyflie",
    "closed_loop_atlas",
    "time_breakdown",
    "latency",
    "pipeline",
    "step",
]


@pytest.fixture(scope="module")
def drawn(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    root = tmp_path_factory.mktemp("figures")
    write_results(root / "results", root / "data")
    out = root / "figures"
    return out, draw_all(Inputs(root / "results", root / "data"), out)


def test_every_figure_is_written_as_png_and_pdf(drawn: tuple[Path, object]) -> None:
    out, result = drawn
    for name in EXPECTED:
        for suffix in (".png", ".pdf"):
            path = out / f"{name}{suffix}"
            assert path in result.paths  # type: ignore[attr-defined]
            assert path.stat().st_size > 1000
    assert (out / "fig1_times_upkie.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "fig1_times_upkie.pdf").read_bytes()[:5] == b"%PDF-"
    # Only the NMPC figure (drawn by `tmpc bench nmpc`) is noted.
    assert [n for n in result.notes if "skipped" in n] == []  # type: ignore[attr-defined]


def test_missing_inputs_are_skipped_with_a_note(tmp_path: Path) -> None:
    result = draw_all(Inputs(tmp_path / "results", tmp_path / "data"), tmp_path / "figures")
    # Only the pipeline diagram needs no input.
    assert sorted({p.stem for p in result.paths}) == ["pipeline"]
    text = "\n".join(result.notes)
    for name in ("speedups.csv", "accuracy.csv", "closed_loop.csv", "sweep.csv"):
        assert name in text
    assert "Fig. 3" in text


def test_only_the_inputs_present_are_drawn(tmp_path: Path) -> None:
    results = tmp_path / "results"
    results.mkdir()
    closed_loop_frame().to_csv(results / "closed_loop.csv", index=False)
    result = draw_all(Inputs(results, tmp_path / "data"), tmp_path / "figures")
    stems = sorted({p.stem for p in result.paths})
    assert stems == ["closed_loop_atlas", "closed_loop_crazyflie", "closed_loop_upkie", "pipeline"]
    assert any("speedups.csv" in n for n in result.notes)


def test_cli_prints_what_it_wrote(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = write_results(tmp_path / "results")
    for name in ("speedups.csv", "sweep.csv", "closed_loop.csv"):
        (results / name).unlink()
    code = main(["figures", "--results", str(results), "--out", str(tmp_path / "figs")])
    printed = capsys.readouterr().out
    assert code == 0
    assert f"wrote {tmp_path / 'figs' / 'fig6_accuracy.png'}" in printed
    assert "skipped Fig. 1/4/5" in printed


def test_a_csv_without_its_columns_is_rejected(tmp_path: Path) -> None:
    pd.DataFrame({"robot": ["upkie"], "oops": [1]}).to_csv(tmp_path / "speedups.csv")
    with pytest.raises(DataNotFoundError, match="mean_full"):
        Inputs(tmp_path).csv("speedups.csv")


def test_reduction_values_read_each_source(tmp_path: Path) -> None:
    inputs = Inputs(write_results(tmp_path / "results", tmp_path / "data"), tmp_path / "data")
    values = reduction_values(
        inputs.csv("accuracy.csv"), inputs.csv("speedups.csv"), inputs.cards()
    ).set_index("robot")
    assert list(values.index) == ["upkie", "crazyflie", "atlas"]
    # transformer at the coverage threshold: reduction 0.88 in the fixture.
    assert values.loc["upkie", "predicted"] == pytest.approx(88.0)
    assert values.loc["atlas", "truly_inactive"] == pytest.approx(92.0)
    assert values.loc["crazyflie", "paper"] == pytest.approx(93.6)
    # sweep: 9 rows predicted of m = 100 for upkie -> 91 % removed.
    assert values.loc["upkie", "sweep"] == pytest.approx(91.0)


def test_speedup_labels_and_stems() -> None:
    assert speedup_label(3.114) == "3.11×"
    assert speedup_label(34.93) == "34.9×"
    assert speedup_label(float("nan")) == ""
    assert stem("times", "crazyflie") == "fig4_times_crazyflie"
    assert stem("closed_loop", "atlas") == "closed_loop_atlas"
    assert (stem("latency"), stem("pipeline")) == ("latency", "pipeline")
    with pytest.raises(ValueError, match="per robot"):
        stem("times")
    with pytest.raises(ValueError, match="unknown figure kind 'nope'"):
        stem("nope")


def test_moving_states_picks_the_largest_ranges() -> None:
    frame = pd.DataFrame(
        {
            "state_0": np.zeros(5),
            "state_1": np.linspace(0, 3, 5),
            "state_2": np.linspace(0, 1, 5),
            "state_3": [np.nan] * 5,
            "state_10": np.linspace(0, 2, 5),
        }
    )
    assert moving_states(frame, count=2) == ["state_1", "state_10"]


def test_cards_fall_back_to_the_committed_copies(tmp_path: Path) -> None:
    results = tmp_path / "results"
    (results / "datasets").mkdir(parents=True)
    (results / "datasets" / "atlas.json").write_text(json.dumps({"robot": "atlas", "copy": True}))
    data = tmp_path / "data"
    (data / "upkie").mkdir(parents=True)
    (data / "upkie" / "card.json").write_text(json.dumps({"robot": "upkie"}))
    cards = Inputs(results, data).cards()
    assert set(cards) == {"upkie", "atlas"} and cards["atlas"]["copy"] is True
