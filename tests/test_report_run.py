"""``tmpc report`` on what the run was: the installed package versions against those the
results record, and the notice that leads a smoke run's report."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from report_fixtures import section, table_row, write_protocol_results

from tmpc.outputs.report import build_report
from tmpc.outputs.report.context import SMOKE_CONFIG, SMOKE_NOTE
from tmpc.outputs.report.versions import INSTALL_LOCKED

EQUAL = "The installed versions equal those recorded with these results"


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("run")
    write_protocol_results(root / "results", root / "data")
    (root / "figures").mkdir()
    return root


def _build(root: Path, installed: dict[str, str] | None = None, results: str = "results") -> str:
    return build_report(
        root / results, root / "figures", root / "paper" / "report.md", root / "data", installed
    )


def _recorded(root: Path) -> dict[str, str]:
    return json.loads((root / "results" / "sweep_run" / "run.json").read_text())["packages"]


def _header(report: str) -> str:
    return report[: report.index("## Summary")]


def test_installed_versions_equal_to_the_recorded_ones_say_so(folders: Path) -> None:
    header = _header(_build(folders, _recorded(folders)))
    assert f"**Package versions.** {EQUAL}" in header
    count = len(_recorded(folders))
    assert f"({count} packages in 3 `run.json` files)" in header  # sweep, closed_loop, nmpc
    assert "differ" not in header and INSTALL_LOCKED not in header


def test_installed_versions_that_differ_are_listed_with_the_lock(
    folders: Path, tmp_path: Path
) -> None:
    root = tmp_path
    shutil.copytree(folders, root, dirs_exist_ok=True)
    recorded = _recorded(root)
    accuracy = {"packages": {**recorded, "scipy": "0.1.0"}}  # one run file recorded another
    (root / "results" / "accuracy.run.json").write_text(json.dumps(accuracy))
    installed = {**recorded, "numpy": "0.0.1", "torch": "missing"}
    header = _header(_build(root, installed))
    assert EQUAL not in header
    count = len(recorded)
    assert (
        f"The installed versions of 3 of the {count} packages differ from those recorded" in header
    )
    assert "may not reproduce exactly" in header and f"`{INSTALL_LOCKED}`" in header
    assert "constraints.txt" in header
    numpy = table_row(header, "`numpy`")
    assert numpy == ["`numpy`", recorded["numpy"], "0.0.1", "every run file"]
    assert table_row(header, "`torch`")[1:3] == [recorded["torch"], "not installed"]
    assert table_row(header, "`scipy`") == [
        "`scipy`", "0.1.0", recorded["scipy"], "results/accuracy.run.json"
    ]  # fmt: skip
    assert "| `pandas` |" not in header


def test_results_without_run_files_say_versions_are_unknown(tmp_path: Path) -> None:
    text = build_report(tmp_path / "results", tmp_path / "figures", tmp_path / "r.md")
    assert "No `run.json` in the results records them" in _header(text)


def test_a_smoke_report_says_so_in_its_first_lines(folders: Path, tmp_path: Path) -> None:
    full = _build(folders, _recorded(folders))
    assert "Smoke run" not in full and SMOKE_NOTE not in full
    shutil.copytree(folders / "results", tmp_path / "results")
    timing = tmp_path / "results" / "reproduce_time.json"
    timing.write_text(json.dumps({"seconds": 300.0, "mode": "smoke"}))
    root = folders
    report = build_report(
        tmp_path / "results", root / "figures", root / "paper" / "report.md", root / "data"
    )
    first = "\n".join(report.splitlines()[:10])
    assert report.startswith("# TransformerMPC reproduced")
    assert "**Smoke run, not results.**" in first and f"`{SMOKE_CONFIG}`" in first
    assert "reduced data" in first and "not results" in first
    assert "runs end to end" in first and "The full run is `./reproduce.sh`." in first
    summary = section(report, "## Summary")
    sentences = summary.split("\n\n")[1]
    assert sentences.startswith(f"**({SMOKE_NOTE})** On the closed-loop protocol")
    step = next(p for p in summary.split("\n\n") if "Beyond the paper" in p)
    assert step.startswith(f"**({SMOKE_NOTE})** Beyond the paper")
