"""``tmpc report`` on both protocols: the headline, the terms, the accuracy tables, the
solver families, labelled statistics, the optional sections, no machine path."""

from __future__ import annotations

import re
import sys
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from report_fixtures import (
    EMPTY,
    IID_DROP,
    STEP_METHODS,
    absolute_paths,
    section,
    table_row,
    write_protocol_results,
)

from tmpc import paper
from tmpc.outputs.report import README_END, README_START, build_report, update_readme
from tmpc.outputs.report.context import pct, times
from tmpc.outputs.report.headline import TERMS, baseline_clause
from tmpc.outputs.report.solver_families import ALGORITHMS, FAMILIES, geomean
from tmpc.outputs.report.step_section import ACCOUNTING_MODULES


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("protocols")
    write_protocol_results(root / "results", root / "data")
    (root / "figures").mkdir()
    return root


def _build(root: Path, results: Path | None = None) -> str:
    return build_report(
        results or root / "results", root / "figures", root / "paper" / "report.md", root / "data"
    )


@pytest.fixture(scope="module")
def report(folders: Path) -> str:
    return _build(folders)


def _accuracy(folders: Path) -> pd.DataFrame:
    return pd.read_csv(folders / "results" / "accuracy.csv")


def _value(frame: pd.DataFrame, protocol: str, robot: str, model: str, column: str) -> float:
    rows = frame[
        (frame.protocol == protocol) & (frame.robot == robot) & (frame.model == model)
        & (frame.threshold_kind.astype(str) == "0.5")
    ]  # fmt: skip
    return float(rows[column].iloc[0])


def test_summary_has_one_column_per_protocol_headline_first(folders: Path, report: str) -> None:
    summary = section(report, "## Summary")
    header = next(line for line in summary.splitlines() if line.startswith("| claim |"))
    assert header.index("ours: closed loop (the paper's protocol)") < header.index(
        "ours: i.i.d. (generalisation)"
    )
    accuracy = _accuracy(folders)
    row = table_row(summary, "transformer exact accuracy, crazyflie")
    expected = [_value(accuracy, p, "crazyflie", "transformer", "exact_accuracy") for p in
                ("closed_loop", "iid")]  # fmt: skip
    assert row[1:4] == [pct(92.0, True), pct(expected[0]), pct(expected[1])]
    assert expected[0] - expected[1] == pytest.approx(IID_DROP)
    assert table_row(summary, "always-empty predictor exact accuracy, upkie")[2] == pct(
        EMPTY["upkie"]
    )


def test_three_sentences_state_the_measured_numbers(folders: Path, report: str) -> None:
    summary = section(report, "## Summary")
    first = summary.split("\n\n")[1]  # the paragraph after the heading
    assert len(re.findall(r"[.!?](?:\s|$)", first.replace("i.i.d.", "iid"))) == 3
    accuracy = _accuracy(folders)
    ours = " / ".join(
        pct(_value(accuracy, "closed_loop", r, "transformer", "exact_accuracy"))
        for r in ("upkie", "crazyflie", "atlas")
    )
    assert f"exact active set of {ours}" in first
    assert "89.0 % / 92.0 % / 95.8 %" in first
    assert " / ".join(pct(EMPTY[r]) for r in ("upkie", "crazyflie", "atlas")) in first
    speedups = pd.read_csv(folders / "results" / "speedups.csv")
    head = speedups[speedups.protocol == "closed_loop"]
    faster = int((head.speedup_tmpc_paper > 1).sum())
    assert f"faster than the solver alone in {faster} of {len(head)}" in first


def test_the_accuracy_sentence_compares_with_the_previous_step_baseline(
    folders: Path, report: str, tmp_path: Path
) -> None:
    first = section(report, "## Summary").split("\n\n")[1].split(" For comparison")[0]
    # fixture: previous_shifted 0.5 on closed loop, the transformer 0.90 / 0.92 / 0.94
    baseline = " / ".join(
        pct(_value(_accuracy(folders), "closed_loop", r, "previous_shifted", "exact_accuracy"))
        for r in ("upkie", "crazyflie", "atlas")
    )
    assert baseline == "50.0 % / 50.0 % / 50.0 %"
    assert (
        "close to the paper's 89.0 % / 92.0 % / 95.8 %, and above the previous step's active "
        f"set shifted by one stage, which is right on {baseline};"
    ) in first
    summary = section(report, "## Summary")
    row = table_row(summary, "previous-step shifted active set exact accuracy, atlas")
    assert row[1:4] == ["(not reported)", "50.0 %", "–"]  # no previous step on i.i.d.
    results = tmp_path / "results"
    results.mkdir()
    for path in (folders / "results").glob("*.csv"):
        (results / path.name).write_bytes(path.read_bytes())
    accuracy = _accuracy(folders)
    better = (accuracy.model == "previous_shifted") & (accuracy.robot != "upkie")
    accuracy.loc[better, "exact_accuracy"] = 0.97
    accuracy.to_csv(results / "accuracy.csv", index=False)
    first = section(_build(folders, results), "## Summary").split("\n\n")[1]
    assert (
        "95.8 %, above the previous step's active set shifted by one stage on upkie and below "
        "it on crazyflie / atlas; that baseline is right on 50.0 % / 97.0 % / 97.0 %;"
    ) in first.split(" For comparison")[0]


def test_baseline_clause_says_above_or_below_as_the_numbers_are_written() -> None:
    ours = {"upkie": 0.902, "crazyflie": 0.878, "atlas": 0.963}
    below = baseline_clause(ours, {"upkie": 0.916, "crazyflie": 0.913, "atlas": 0.973})
    assert below == (
        ", but below the previous step's active set shifted by one stage, which is right on "
        "91.6 % / 91.3 % / 97.3 %"
    )
    level = baseline_clause({"upkie": 0.9021}, {"upkie": 0.9024})  # both 90.2 %
    assert level.startswith(", and level with the previous step's")
    assert baseline_clause(ours, {}) == ""
    assert baseline_clause(ours, {"atlas": 0.5}).endswith("right on 50.0 % (atlas)")


def test_readme_block_defines_every_term_before_the_table(folders: Path, tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nintro\n\n{README_START}\nold table\n{README_END}\n\n## After\n")
    (tmp_path / "paper").mkdir()
    report = tmp_path / "paper" / "report.md"
    update_readme(readme, folders / "results", folders / "figures", report, folders / "data")
    text = readme.read_text()
    block = text.split(README_START)[1].split(README_END)[0]
    assert "old table" not in block and text.endswith("## After\n")
    glossary, table_start = block.index("Terms used below"), block.index("| claim |")
    assert glossary < table_start
    for word in ("paper-formula", "end-to-end", "hot", "`kkt_hot`", "coverage", "reduction"):
        assert block.index(word) > glossary, word  # first used in the glossary or later
    first = block.index("protocol")
    assert block[first : first + 12] == "protocol (te", "the sentences define 'protocol' inline"
    assert len(TERMS) == len({term for term, _ in TERMS})
    assert "[paper/report.md](paper/report.md)" in block
    assert not absolute_paths(block) and str(tmp_path) not in block


def test_accuracy_tables_per_protocol_with_labelled_statistics(folders: Path, report: str) -> None:
    closed = section(report, "### Accuracy, closed loop")
    iid = section(report, "### Accuracy, i.i.d.")
    header = next(line for line in closed.splitlines() if line.startswith("| model |"))
    for label in (
        "exact accuracy @0.5",
        "exact accuracy, non-empty sets @0.5",
        "exact accuracy, unseen sets @0.5",
        "coverage @cov",
        "reduction @cov",
    ):
        assert label in header  # fmt: skip
    accuracy = _accuracy(folders)
    upkie = closed.split("**Crazyflie")[0]
    row = table_row(upkie, "transformer")
    assert row[3] == pct(_value(accuracy, "closed_loop", "upkie", "transformer",
                                "exact_accuracy_nonempty"))  # fmt: skip
    assert row[4] == pct(_value(accuracy, "closed_loop", "upkie", "transformer",
                                "exact_accuracy_unseen"))  # fmt: skip
    assert table_row(upkie, "previous_shifted (baseline)")[1] == "50.0 %"
    assert table_row(upkie, "all_inactive (baseline)")[1] == pct(EMPTY["upkie"])
    assert "previous_shifted" not in iid.split("Baselines")[0]
    assert f"200 test problems, {pct(1 - EMPTY['upkie'])} non-empty" in upkie


def test_one_explanation_per_solver_family(folders: Path, report: str) -> None:
    reasons = section(report, "### Why the speedup differs per solver")
    paragraphs = [p for p in reasons.split("\n\n") if p.startswith("**")]
    assert len(paragraphs) == len(FAMILIES) == 3
    for (heading, how), paragraph in zip(FAMILIES.values(), paragraphs, strict=True):
        assert paragraph.startswith(f"**{heading}:") and how in paragraph
    assert "highs (primal active set, HiGHS's default QP solver)" in paragraphs[0]
    assert ALGORITHMS["highs"][1] == "active" and ALGORITHMS["piqp"][1] == "interior"
    assert not re.search(r"\([^()]*\(", reasons), "no nested parentheses"
    speedups = pd.read_csv(folders / "results" / "speedups.csv")
    head = speedups[speedups.protocol == "closed_loop"]
    interior = head[head.solver.isin(["cvxopt", "ecos", "piqp"])]
    assert f"paper-formula speedup {times(geomean(interior.speedup_tmpc_paper))}" in paragraphs[1]
    reached = int((interior.speedup_tmpc_paper >= interior.paper_speedup).sum())
    assert f"the paper's reached in {reached} of {len(interior)}" in paragraphs[1]
    assert reasons.count("An interior-point method keeps every inequality") == 1


def test_nmpc_table_labels_each_statistic(folders: Path, report: str) -> None:
    nmpc = section(report, "## 5.")
    header = next(line for line in nmpc.splitlines() if line.startswith("| K |"))
    assert "mean [ms]" in header and "× (ratio of means)" in header
    assert "median [ms]" in header and "× (ratio of medians)" in header
    frame = pd.read_csv(folders / "results" / "nmpc.csv")
    at_k = frame[frame.obstacles == 100].groupby("method")["seconds_total"]
    row = table_row(nmpc, "100 | learned")
    columns = [c.strip() for c in header.strip("|").split("|")]
    medians = at_k.median()
    assert row[columns.index("× (ratio of medians)")] == times(medians["full"] / medians["learned"])
    means = at_k.mean()
    assert row[columns.index("× (ratio of means)")] == times(means["full"] / means["learned"])


def test_step_section_compares_tmpc_step_with_daqp_lean_hot(folders: Path, report: str) -> None:
    step = section(report, "### One MPC step")
    assert table_row(step, "closed-loop | upkie | tmpc_step")[4] == "10"
    # fixture: tmpc_step 10 µs, daqp_lean_hot 25 µs (medians), 30 and 45 µs (p99)
    assert f"upkie closed-loop {times(2.5)} / {times(1.5)}" in step
    assert "lower median in 6 of 6 robot × protocol pairs" in step


def test_step_section_compares_the_hard_and_switch_steps_apart(
    folders: Path, tmp_path: Path
) -> None:
    from results_fixtures import step_frame as segmented_step_frame

    results = tmp_path / "results"
    results.mkdir()
    for path in (folders / "results").glob("*.csv"):
        (results / path.name).write_bytes(path.read_bytes())
    segmented_step_frame().to_csv(results / "step.csv", index=False)
    step = section(_build(folders, results), "### One MPC step")
    hard = next(line for line in step.splitlines() if "(segment `hard`)" in line)
    assert hard.startswith("On the steps whose optimal active set is not the previous step's")
    # fixture: tmpc_step 4 (1 + r) µs, daqp_lean_hot 20 (1 + r) µs on every segment
    assert f"upkie closed-loop {times(5.0)}" in hard and "(at least as fast in 3 of 3)" in hard
    switch = next(line for line in step.splitlines() if "(segment `switch`)" in line)
    assert "crazyflie" in switch and "atlas" not in switch  # Atlas has no reference
    assert "| hard |" in step  # the table names each row's segment


def test_optional_sections_appear_only_with_their_csv(
    folders: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    results = tmp_path / "results"
    results.mkdir()
    for path in (folders / "results").glob("*.csv"):
        if path.name != "step.csv":
            (results / path.name).write_bytes(path.read_bytes())
    text = _build(folders, results)
    assert "### One MPC step" not in text and "accounting.csv" not in text
    (results / "accounting.csv").write_text("form,robot\nsparse,upkie\n")
    for name in ACCOUNTING_MODULES:  # not installed
        monkeypatch.setitem(sys.modules, name, None)
    assert "`accounting.csv` exists, but this tmpc has no module" in _build(folders, results)
    module = types.ModuleType(ACCOUNTING_MODULES[-1])
    module.accounting_section = lambda path: f"### Sparse vs condensed\n\nread {path.name}\n"  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, ACCOUNTING_MODULES[-1], module)
    text = _build(folders, results)
    assert "### Sparse vs condensed\n\nread results\n" in text
    assert text.index("### Sparse vs condensed") < text.index("### Why the speedup differs")


def test_report_has_no_absolute_path(folders: Path, report: str) -> None:
    assert folders.is_absolute() and str(folders) not in report
    assert not absolute_paths(report), absolute_paths(report)[:5]
    assert "from `results` (CSVs and run files), `data` (dataset cards)" in report


def test_legacy_results_count_as_iid(tmp_path: Path) -> None:
    from results_fixtures import write_results

    write_results(tmp_path / "results", tmp_path / "data")
    text = build_report(tmp_path / "results", tmp_path / "f", tmp_path / "r.md", tmp_path / "data")
    header = next(line for line in text.splitlines() if line.startswith("| claim |"))
    assert "ours: i.i.d. (generalisation)" in header and "closed loop" not in header
    assert "On the i.i.d. protocol" in text
    assert np.isfinite(paper.ACCURACY["transformer"]["upkie"])


def test_the_summary_leads_with_the_certified_step(folders: Path, report: str) -> None:
    (_, ours_median, ours_p99), (_, lean_median, lean_p99) = STEP_METHODS[:2]
    summary = report[report.index("## Summary") : report.index("## 1.")]
    cell = f"{times(lean_median / ours_median)} / {times(lean_p99 / ours_p99)}"
    for robot in ("upkie", "crazyflie", "atlas"):
        row = next(line for line in summary.splitlines() if line.startswith(
            f"| certified step over lean hot DAQP (median / p99), {robot} |"))  # fmt: skip
        assert row.count(cell) == 2  # closed loop and i.i.d.
    assert "as fast at the median as a lean hot-started DAQP loop" in summary


def test_the_episode_length_effect_on_the_empty_share_is_stated() -> None:
    from tmpc.outputs.report.claims import _episode_lines

    card = {"episodes": {"episode_steps": 50, "empty_share_if_steps": {"10": 0.4, "50": 0.865}}}
    ctx = types.SimpleNamespace(cards_of=lambda protocol: {"crazyflie": card})
    (line, _) = _episode_lines(ctx, "closed_loop")  # type: ignore[arg-type]
    assert line.startswith("The episodes are 50 steps long")
    assert "crazyflie: 40.0 % at 10, 86.5 % at 50" in line
    assert _episode_lines(types.SimpleNamespace(cards_of=lambda p: {"upkie": {}}), "iid") == []  # type: ignore[arg-type]


def test_episode_lengths_are_listed_in_numeric_order() -> None:
    from tmpc.outputs.report.claims import _episode_lines

    card = {"episodes": {"episode_steps": 50, "empty_share_if_steps": {"10": 0.4, "5": 0.2}}}
    (line, _) = _episode_lines(types.SimpleNamespace(cards_of=lambda p: {"upkie": card}), "x")  # type: ignore[arg-type]
    assert "upkie: 20.0 % at 5, 40.0 % at 10" in line
