"""``tmpc report``: every claim section, numbers that come back from the CSVs, missing inputs.

The fixture has both protocols (``tests/report_fixtures.py``): the headline
(``closed_loop``) tables hold the fixture's numbers, the ``iid`` ones follow.
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest
from report_fixtures import section, table_row, write_protocol_results

from tmpc import paper
from tmpc.cli.main import main
from tmpc.outputs.report import SECTION_TITLES, build_report
from tmpc.outputs.report.context import ms, pct, table, times

FIGURES = ("fig1_times_upkie", "closed_loop_atlas", "fig3_reduction", "fig6_accuracy")


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("report")
    write_protocol_results(root / "results", root / "data")
    figures = root / "figures"
    figures.mkdir()
    for name in FIGURES:  # the report only links them: empty files will do
        (figures / f"{name}.png").write_bytes(b"")
    return root


@pytest.fixture(scope="module")
def report(folders: Path) -> str:
    return build_report(
        folders / "results", folders / "figures", folders / "paper" / "report.md", folders / "data"
    )


def test_every_claim_has_itssection(report: str) -> None:
    for title in SECTION_TITLES:
        assert title in report
    for heading in ("the paper's Fig. 1", "the paper's Fig. 4", "the paper's Fig. 5"):
        assert heading in report
    assert "Why not just use the fastest solver?" in report
    assert "Not measured yet" not in report


def test_timing_numbers_come_from_speedups_csv(folders: Path, report: str) -> None:
    speedups = pd.read_csv(folders / "results" / "speedups.csv")
    speedups = speedups[speedups.protocol == "closed_loop"].set_index(["robot", "solver"])
    upkie = section(report, "### Upkie")
    accounting, end_to_end = upkie.split("End to end (mean times in ms")
    row = table_row(accounting, "daqp")
    assert row[4] == ms(speedups.loc[("upkie", "daqp"), "mean_full_solver_only"])
    assert row[6] == times(speedups.loc[("upkie", "daqp"), "speedup_tmpc_paper"])
    assert row[7] == pct(speedups.loc[("upkie", "daqp"), "alpha"])
    # The paper's columns are tmpc.paper's, in ms: 1.1549e-2 s -> 11.55 ms.
    assert table_row(accounting, "cvxopt")[1] == ms(paper.TIMES["upkie"]["cvxopt"][0]) == "11.55"
    row = table_row(end_to_end, "qpoases")  # solver, full, full_warm, ×, full_hot, ×, tmpc, ×, ...
    assert float(row[6]) == pytest.approx(
        1e3 * speedups.loc[("upkie", "qpoases"), "mean_tmpc"], rel=1e-3
    )
    assert row[7] == times(speedups.loc[("upkie", "qpoases"), "speedup_tmpc"])


def test_fastest_solver_comparison(folders: Path, report: str) -> None:
    speedups = pd.read_csv(folders / "results" / "speedups.csv")
    atlas = speedups[(speedups.robot == "atlas") & (speedups.protocol == "closed_loop")]
    row = table_row(
        section(report, "### Why not just use the fastest solver?"), "closed-loop | atlas"
    )
    fastest = atlas.loc[atlas.mean_full.idxmin()]
    best = atlas.loc[atlas.mean_tmpc.idxmin()]
    assert row[2] == f"{fastest.solver} {ms(fastest.mean_full)}"
    assert row[4] == f"{best.solver} {ms(best.mean_tmpc)}"
    assert row[5] == times(fastest.mean_full / best.mean_tmpc)
    summary = table_row(
        section(report, "## Summary"), "end to end over the fastest plain solver, atlas"
    )
    assert summary[2].startswith(
        f"tmpc ({best.solver}) {times(fastest.mean_full / best.mean_tmpc)}, analytic"
    )
    assert f"over {fastest.solver} cold" in summary[2]


def test_no_loss_section_counts_uncertified_answers(folders: Path, tmp_path: Path) -> None:
    results = tmp_path / "results"
    results.mkdir()
    for path in (folders / "results").glob("*.csv"):
        (results / path.name).write_bytes(path.read_bytes())
    text = build_report(results, folders / "figures", tmp_path / "report.md", folders / "data")
    assert "**0 uncertified answers**" in text
    sweep = pd.read_csv(results / "sweep.csv")
    sweep.loc[sweep.index[(sweep.method == "tmpc")][:2], "certified"] = False
    sweep.to_csv(results / "sweep.csv", index=False)
    text = build_report(results, folders / "figures", tmp_path / "report.md", folders / "data")
    assert "**2 uncertified answers**" in text
    assert table_row(section(text, "## 4."), "closed-loop | tmpc")[3] == "2"
    assert table_row(section(text, "## 4."), "i.i.d. | tmpc")[3] == "0"


def test_summary_rows(report: str) -> None:
    summary = section(report, "## Summary")
    # fixture: full NMPC 0.1 s at K = 100, learned removal 5 ms -> 20x.
    nmpc = table_row(summary, "NMPC speedup (ratio of mean times), learned removal, K = 100")
    assert nmpc[2] == "20.00×"
    assert table_row(summary, "no loss: largest closed-loop state gap")[2:4] == [
        "1.00e-09",
        "(not run)",
    ]
    assert table_row(summary, "reduction, crazyflie")[1:4] == ["93.6 %", "88.0 %", "88.0 %"]


def test_accuracy_reduction_and_context(report: str) -> None:
    accuracy = section(report, "### Accuracy, closed loop")
    upkie = accuracy.split("**Crazyflie")[0]
    # fixture: transformer exact accuracy 0.9 at 0.5 on upkie, paper 89 %.
    assert table_row(upkie, "transformer")[1:3] == ["90.0 %", "89.0 %"]
    assert table_row(section(report, "## 2."), "closed-loop | atlas")[2] == "88.0 %"
    assert "20.6 min" in report  # reproduce_time.json: 1234.5 s
    assert paper.MACHINE in report
    assert "4 / 1" in table_row(section(report, "## 6."), "upkie")
    assert table_row(section(report, "## 6."), "closed-loop | upkie")[6] == "84.0 %"  # card


def test_figures_are_embedded_by_relative_path(report: str) -> None:
    assert "](../figures/fig1_times_upkie.png)" in report
    assert "](../figures/closed_loop_atlas.png)" in report
    assert "figure `nmpc_time_vs_k` not drawn yet" in report


def test_missing_inputs_say_so(tmp_path: Path) -> None:
    text = build_report(tmp_path / "results", tmp_path / "figures", tmp_path / "r.md")
    for title in SECTION_TITLES:
        assert title in text
    for name in ("speedups.csv", "accuracy.csv", "sweep.csv", "closed_loop.csv", "nmpc.csv"):
        assert f"`results/{name}` does not exist" in text  # no machine path
    assert str(tmp_path) not in text


def test_cli_writes_the_report(folders: Path, tmp_path: Path) -> None:
    out = tmp_path / "paper" / "report.md"
    args = ["report", "--results", str(folders / "results"), "--figures"]
    code = main(
        [*args, str(folders / "figures"), "--data", str(folders / "data"), "--out", str(out)]
    )
    assert code == 0
    assert out.read_text().startswith("# TransformerMPC reproduced")


def test_table_and_number_formats() -> None:
    assert table(["a", "b"], [[1, 2]], "l") == ["| a | b |", "|:---|---:|", "| 1 | 2 |", ""]
    assert ms(1.23456e-4) == "0.1235"
    assert times(float("nan")) == "–"
    assert re.fullmatch(r"\d+\.\d %", pct(0.936))
