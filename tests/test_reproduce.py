"""./reproduce.sh: stages, resumption, the settings of every entry point, and the whole
smoke reproduction on tiny data."""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from tmpc.cli import reproduce
from tmpc.cli.commands import COMMANDS
from tmpc.cli.main import main
from tmpc.config import REPO_ROOT, field_docs, from_dict, load_yaml
from tmpc.errors import ConfigError, TmpcError


def fake_runs(monkeypatch: pytest.MonkeyPatch, out: Path) -> list[reproduce.Invocation]:
    """Record the commands instead of running them, and create each stage's outputs."""
    calls: list[reproduce.Invocation] = []

    def run_command(invocation: reproduce.Invocation, log: Path) -> None:
        calls.append(invocation)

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
    rerun = {invocation.command[-1] for invocation in calls[first:]}
    assert rerun == {"sweep", "figures", "report"}  # the sweep and what reads it
    before = len(calls)
    reproduce.run_stages(config, tmp_path, {"solvers"})
    assert {i.command[-1] for i in calls[before:] if i.command[0] == "bench"} == {"solvers"}


def test_unknown_stage_and_failing_command_are_reported(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = load_yaml(REPO_ROOT / "configs" / "smoke.yaml")
    with pytest.raises(ConfigError, match="unknown stage"):
        reproduce.run_stages(config, tmp_path, {"nope"})

    def failing(invocation: reproduce.Invocation, log: Path) -> None:
        raise TmpcError(f"`tmpc {' '.join(invocation.command)}` failed")

    monkeypatch.setattr(reproduce, "_run_command", failing)
    with pytest.raises(TmpcError, match="failed"):
        reproduce.run_stages(config, tmp_path, set())
    assert not (tmp_path / ".stages" / "data.json").exists()  # a failed stage is not stamped


def test_stage_settings_are_built_from_the_config_sections(tmp_path: Path) -> None:
    from tmpc.experiments.sweep import SweepSettings

    config = load_yaml(REPO_ROOT / "configs" / "smoke.yaml")
    plan = reproduce.plan(config, tmp_path)
    (sweep,) = plan["sweep"]
    assert sweep.command == ("bench", "sweep") and isinstance(sweep.settings, SweepSettings)
    assert (sweep.settings.n_instances, sweep.settings.repeats, sweep.settings.warmup) == (10, 1, 1)
    assert sweep.settings.robots == ("upkie", "crazyflie", "atlas")
    assert sweep.settings.data_dir == tmp_path / "datasets" and sweep.settings.quiet
    assert sweep.settings.protocols == ("closed_loop", "iid")
    data = {i.name: i.settings for i in plan["data"]}
    assert sorted(data) == [
        f"data-{p}-{r}" for p in ("closed_loop", "iid") for r in ("atlas", "crazyflie", "upkie")
    ]
    upkie = data["data-iid-upkie"]
    assert (upkie.robot, upkie.n, upkie.chunk_size, upkie.sampler) == ("upkie", 400, 200, "random")
    assert upkie.out == tmp_path / "datasets" / "iid" / "upkie"
    assert upkie.card_copy == tmp_path / "results" / "datasets" / "iid"
    closed = data["data-closed_loop-upkie"]
    assert (closed.sampler, closed.episode_steps) == ("closed_loop", 20)
    assert closed.out == tmp_path / "datasets" / "closed_loop" / "upkie"
    train = {i.name: i.settings for i in plan["train"]}
    assert train["train-closed_loop-atlas"].out == tmp_path / "models" / "closed_loop" / "atlas"
    (inference,) = plan["inference"]
    assert inference.settings.model_dir == tmp_path / "models" / "closed_loop"
    (solvers,) = plan["solvers"]
    assert solvers.settings.problems == ("LIPMWALK0", "WHLIPBAL0", "WHLIPBAL1")
    assert all(i.settings.model == "all" and i.settings.epochs == 3 for i in plan["train"])
    (report,) = plan["report"]
    assert report.settings.readme is None  # no README.md under tmp_path


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"sweep": {"n_instanses": 3}}, r"n_instanses; known fields: .*n_instances"),
        ({"closedloop": {"steps": "ten"}}, r"section closedloop.steps must be an integer"),
        ({"data": {"out": "elsewhere"}}, r"out is set by the reproduction itself"),
        ({"sweeep": {}}, r"unknown key\(s\) sweeep; known keys: mode, robots, protocols, data"),
        ({"protocols": {"replay": {}}}, r"unknown protocol 'replay'; protocols: closed_loop, iid"),
        ({"protocols": {"iid": {"sampler": "closed_loop"}}}, r"protocol iid uses sampler 'random'"),
        ({"solvers": "all"}, r"section solvers must be a mapping"),
    ],
)
def test_a_wrong_section_is_rejected_before_any_stage_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, change: dict[str, Any], message: str
) -> None:
    calls = fake_runs(monkeypatch, tmp_path)
    config = {**load_yaml(REPO_ROOT / "configs" / "smoke.yaml"), **change}
    with pytest.raises(ConfigError, match=message):
        reproduce.run_stages(config, tmp_path, set())
    assert calls == []


def test_a_stage_runs_its_command_with_the_settings_in_a_yaml_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (invocation,) = reproduce.plan(load_yaml(REPO_ROOT / "configs" / "smoke.yaml"), tmp_path)[
        "closedloop"
    ]
    ran: list[list[str]] = []

    def fake_run(command: list[str], **kwargs: Any) -> subprocess.CompletedProcess[str]:
        ran.append(command)
        return subprocess.CompletedProcess(command, 0)

    monkeypatch.setattr(subprocess, "run", fake_run)
    log = tmp_path / "closedloop.log"
    reproduce._run_command(invocation, log)
    (command,) = ran
    assert command[-4:] == ["bench", "closedloop", "--settings", str(tmp_path / "closedloop.yaml")]
    written = load_yaml(tmp_path / "closedloop.yaml")
    assert from_dict(type(invocation.settings), written) == invocation.settings
    assert "$ tmpc bench closedloop --settings" in log.read_text()


@pytest.mark.parametrize("words", list(COMMANDS))
def test_every_entry_point_has_one_documented_frozen_settings_dataclass(
    words: tuple[str, ...], capsys: pytest.CaptureFixture[str]
) -> None:
    cls = COMMANDS[words].settings_class()
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen  # type: ignore[attr-defined]
    docs = field_docs(cls)
    assert all(docs.get(f.name) for f in dataclasses.fields(cls)), docs
    with pytest.raises(SystemExit) as exit_info:
        main([*words, "--help"])
    assert exit_info.value.code == 0
    help_text = capsys.readouterr().out
    assert all(f"--{f.name.replace('_', '-')}" in help_text for f in dataclasses.fields(cls))


def _settings(words: tuple[str, ...], *argv: str) -> Any:
    command = COMMANDS[words]
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return command.settings_from_args(parser.parse_args(list(argv)))


def test_settings_come_from_defaults_then_the_file_then_the_options(tmp_path: Path) -> None:
    path = tmp_path / "sweep.yaml"
    path.write_text("n_instances: 7\nrepeats: 2\nrobots: [atlas]\nquiet: true\n")
    settings = _settings(("bench", "sweep"), "--config", str(path), "--n", "5", "--no-quiet")
    assert (settings.n_instances, settings.repeats, settings.warmup) == (5, 2, 10)
    assert settings.robots == ("atlas",) and not settings.quiet
    words = ("--robots", "upkie,crazyflie", "atlas", "--solvers", "daqp", "--models", "m")
    settings = _settings(("bench", "sweep"), *words)
    assert settings.robots == ("upkie", "crazyflie", "atlas") and settings.solvers == ("daqp",)
    assert settings.model_dir == Path("m")
    (tmp_path / "data.yaml").write_text("robot: upkie\nrobot_config: {horizon: 4, a: 1}\n")
    data = _settings(("data",), "--config", str(tmp_path / "data.yaml"), "--override", "a=2",
                     "--fallback-solvers", "")  # fmt: skip
    assert data.robot_config == {"horizon": 4, "a": 2} and data.fallback_solvers == ()
    assert _settings(("bench", "solvers"), "--problems", "WHLIPBAL").problems == ("WHLIPBAL",)


def test_a_wrong_settings_file_or_option_names_the_field(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("calls: 10\nbatches: 3\n")
    with pytest.raises(ConfigError, match=r"unknown field\(s\) batches; known fields: .*batch"):
        _settings(("bench", "inference"), "--settings", str(path))
    path.write_text("calls: many\n")
    with pytest.raises(ConfigError, match=r"calls must be an integer"):
        _settings(("bench", "inference"), "--settings", str(path))
    with pytest.raises(ConfigError, match=r"give --robot"):
        _settings(("train",))
    with pytest.raises(ConfigError, match=r"repeats must be >= 1"):
        _settings(("bench", "solvers"), "--repeats", "0")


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


@pytest.mark.parametrize("config_name", ["paper.yaml", "smoke.yaml"])
def test_stage_outputs_lie_in_the_generated_folders(config_name: str) -> None:
    # data/ holds the reference data only: a stage that wrote or awaited files there would
    # mix generated datasets into it (and never find its outputs, rerunning every time)
    config = load_yaml(REPO_ROOT / "configs" / config_name)
    for stage in reproduce.STAGES:
        for path in stage.outputs(config):
            assert not path.startswith("data/"), (stage.name, path)
