"""./reproduce.sh: stages, resumption, and the whole smoke reproduction on tiny data."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from tmpc.cli import reproduce
from tmpc.config import REPO_ROOT, load_yaml
from tmpc.errors import ConfigError, TmpcError


def fake_runs(monkeypatch: pytest.MonkeyPatch, out: Path) -> list[list[str]]:
    """Record the commands instead of running them, and create each stage's outputs."""
    calls: list[list[str]] = []

    def run_command(argv: list[str], log: Path) -> None:
        calls.append(argv)

    monkeypatch.setattr(reproduce, "_run_command", run_command)
    config = load_yaml(REPO_ROOT / "configs" / "smoke.yaml")
    for stage in reproduce.STAGES:
        for path in stage.outputs(config):
            (out / path).parent.mkdir(parents=True, exist_ok=True)
            (out / path).write_text("x")
    return calls


def test_finished_stages_are_skipped_and_changed_inputs_rerun(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_runs(monkeypatch, tmp_path)
    config = load_yaml(REPO_ROOT / "configs" / "smoke.yaml")
    reproduce.run_stages(config, tmp_path, set())
    first = len(calls)
    assert first > len(reproduce.STAGES)  # data and train run once per robot
    reproduce.run_stages(config, tmp_path, set())
    assert len(calls) == first  # everything up to date
    config["sweep"] = {**config["sweep"], "repeats": 2}
    reproduce.run_stages(config, tmp_path, set())
    rerun = {argv[1] if argv[0] == "bench" else argv[0] for argv in calls[first:]}
    assert rerun == {"sweep", "figures", "report"}  # the sweep and what reads it
    before = len(calls)
    reproduce.run_stages(config, tmp_path, {"solvers"})
    assert {argv[1] for argv in calls[before:] if argv[0] == "bench"} == {"solvers"}


def test_unknown_stage_and_failing_command_are_reported(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = load_yaml(REPO_ROOT / "configs" / "smoke.yaml")
    with pytest.raises(ConfigError, match="unknown stage"):
        reproduce.run_stages(config, tmp_path, {"nope"})

    def failing(argv: list[str], log: Path) -> None:
        raise TmpcError(f"`tmpc {' '.join(argv)}` failed")

    monkeypatch.setattr(reproduce, "_run_command", failing)
    with pytest.raises(TmpcError, match="failed"):
        reproduce.run_stages(config, tmp_path, set())
    assert not (tmp_path / ".stages" / "data.json").exists()  # a failed stage is not stamped


@pytest.mark.slow
def test_smoke_reproduction_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "smoke"
    command = [str(REPO_ROOT / "reproduce.sh"), "--smoke", "--out", str(out)]
    result = subprocess.run(command, capture_output=True, text=True, check=False, timeout=1200)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    for name in ("accuracy", "inference", "solvers", "sweep", "speedups", "closed_loop", "nmpc"):
        frame: Any = pd.read_csv(out / "results" / f"{name}.csv")
        assert len(frame) > 0, name
    sweep = pd.read_csv(out / "results" / "sweep.csv")
    accelerated = sweep[sweep["method"].isin(["tmpc", "oracle", "kkt"])]
    assert accelerated["certified"].astype(bool).all()  # never an uncertified answer
    assert set(sweep["solver"]) == {"cvxopt", "daqp", "ecos", "highs", "piqp", "proxqp", "qpoases"}
    assert (out / "figures" / "fig1_times_upkie.png").stat().st_size > 0
    report = (out / "paper" / "report.md").read_text()
    assert "## 1. Computation time" in report
    timing = json.loads((out / "results" / "reproduce_time.json").read_text())
    assert timing["mode"] == "smoke" and timing["seconds"] > 0
    again = subprocess.run(command, capture_output=True, text=True, check=False, timeout=600)
    assert again.returncode == 0
    assert again.stdout.count("up to date, skipped") == len(reproduce.STAGES)
