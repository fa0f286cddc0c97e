"""What a newcomer meets first: quiet logs, the script's own usage, true hints, forgiving names.

* progress bars never write ``\\r`` redraws into a redirected log (stderr not a TTY), and
  every bar goes through the one policy, :func:`tmpc.config.progress_bar`;
* ``./reproduce.sh`` with an unknown option prints the script's usage, not ``tmpc``'s;
* hints name the dataset layout ``datasets/<protocol>/<robot>``;
* solver names are case-insensitive; results keep the canonical lower-case name.
"""

from __future__ import annotations

import ast
import io
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

import tmpc.robots
from tmpc.cli.main import main
from tmpc.config import REPO_ROOT
from tmpc.errors import CheckpointError, SolverNotAvailableError
from tmpc.qp.program import QP
from tmpc.solvers import available_solvers, get_adapter, solve

TINY_MODELS = """
classifier: {d_model: 8, n_heads: 2, n_layers: 1, d_feedforward: 16}
warm_start: {d_model: 8, n_heads: 2, n_layers: 1, d_feedforward: 16}
classifier_training: {batch_size: 64}
"""


class _Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


@pytest.fixture(scope="module")
def upkie_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny Upkie dataset (i.i.d. sampler) and a tiny models config beside it."""
    from tmpc.datasets.generate import generate
    from tmpc.datasets.spec import GenerationConfig

    root = tmp_path_factory.mktemp("newcomer")
    config = GenerationConfig(n=200, chunk_size=100, fallback_solvers=())
    generate("upkie", root / "iid" / "upkie", config, quiet=True)
    (root / "tiny.yaml").write_text(TINY_MODELS)
    return root


# -- 1. progress bars: one policy, never in a log ---------------------------------------------


def test_progress_bar_shows_on_a_terminal_only() -> None:
    from tmpc.config import progress_bar

    terminal, log = _Terminal(), io.StringIO()
    for _ in progress_bar(range(50), file=terminal, mininterval=0):
        pass
    for _ in progress_bar(range(50), file=log, mininterval=0):
        pass
    for _ in progress_bar(range(50), file=_Terminal(), quiet=True):
        pass
    assert "\r" in terminal.getvalue() and "50/50" in terminal.getvalue()
    assert log.getvalue() == ""


def test_progress_bar_follows_stderr_when_no_stream_is_given(capsys) -> None:
    from tmpc.config import progress_bar

    for _ in progress_bar(range(2000), mininterval=0):
        pass
    assert "\r" not in capsys.readouterr().err  # pytest's capture is not a TTY


def test_tqdm_is_used_through_progress_bar_only() -> None:
    users = set()
    for path in (REPO_ROOT / "tmpc").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            if any(name.split(".")[0] == "tqdm" for name in names):
                users.add(str(path.relative_to(REPO_ROOT)))
    assert users == {"tmpc/config.py"}


def test_train_writes_no_progress_redraws_into_a_redirected_log(upkie_data: Path, capsys) -> None:
    pytest.importorskip("torch")
    # no --quiet: the bars are on, and stderr is pytest's capture, not a TTY
    status = main(
        ["train", "--robot", "upkie", "--data", str(upkie_data / "iid" / "upkie"),
         "--out", str(upkie_data / "models"), "--config", str(upkie_data / "tiny.yaml"),
         "--model", "transformer", "--epochs", "3", "--device", "cpu"]
    )  # fmt: skip
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert "\r" not in captured.err and "\r" not in captured.out
    assert (upkie_data / "models" / "transformer" / "model.json").is_file()


# -- 2. ./reproduce.sh: its own usage -----------------------------------------------------------


def test_reproduce_sh_with_an_unknown_option_prints_its_own_usage() -> None:
    run = subprocess.run(
        ["bash", str(REPO_ROOT / "reproduce.sh"), "--bogus"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=120, check=False,
    )  # fmt: skip
    output = run.stdout + run.stderr
    assert run.returncode != 0
    assert "usage: ./reproduce.sh" in output and "./reproduce.sh: error" in output
    assert "--bogus" in output and "--smoke" in output and "--force" in output
    assert "usage: tmpc [-h] COMMAND" not in output
    assert "tmpc reproduce: config" not in output and "[1/" not in output  # no stage started


def test_an_unknown_option_of_a_command_prints_that_commands_usage(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--robot", "upkie", "--bogus"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2
    assert "usage: tmpc train" in err and "--bogus" in err and "--robot" in err


# -- 3. hints name the dataset layout -------------------------------------------------------------


def test_train_without_a_dataset_names_the_dataset_layout(tmp_path: Path, capsys) -> None:
    pytest.importorskip("torch")
    status = main(
        ["train", "--robot", "crazyflie", "--data", str(tmp_path / "nowhere"), "--device", "cpu"]
    )
    err = capsys.readouterr().err
    assert status == 2
    assert "datasets/<protocol>/<robot>" in err and "datasets/closed_loop/crazyflie" in err
    assert "tmpc data --robot crazyflie" in err


def test_train_on_another_robots_dataset_names_the_dataset_layout(upkie_data: Path, capsys) -> None:
    pytest.importorskip("torch")
    status = main(
        ["train", "--robot", "atlas", "--data", str(upkie_data / "iid" / "upkie"),
         "--out", str(upkie_data / "x"), "--model", "all_inactive", "--quiet"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert status == 2
    assert "datasets/closed_loop/atlas" in err and "--data datasets/atlas " not in err


def test_a_model_of_another_robot_names_the_models_layout(tmp_path: Path) -> None:
    from tmpc.learn.checkpoint import FORMAT, MODEL_FILE, read_model_json

    meta = {"format": FORMAT, "kind": "x", "name": "x", "robot": "upkie", "spec": {}, "files": {}}
    (tmp_path / MODEL_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"models/closed_loop/atlas") as error:
        read_model_json(tmp_path, "atlas")
    assert "models/atlas/" not in str(error.value)


# -- 4. solver names are case-insensitive ------------------------------------------------------


def _box_qp() -> QP:
    """min ½|z|² + z₁ + z₂ s.t. z₁ <= -1, z₂ <= 0.5: z* = (-1, -1)."""
    return QP(np.eye(2), np.array([1.0, 1.0]), np.eye(2), np.array([-1.0, 0.5]))


@pytest.mark.parametrize(("given", "canonical"), [("DAQP", "daqp"), ("ProxQP", "proxqp")])
def test_solver_names_are_case_insensitive(given: str, canonical: str) -> None:
    if canonical not in available_solvers():
        pytest.skip(f"{canonical} is not installed")
    solution = solve(_box_qp(), given)
    assert solution.optimal and solution.solver == canonical
    np.testing.assert_allclose(solution.x, [-1.0, -1.0], atol=1e-8)
    assert get_adapter(given) is get_adapter(canonical)
    assert get_adapter(f" {given} ").name == canonical


def test_an_unknown_solver_still_names_the_accepted_ones() -> None:
    for call in (lambda: get_adapter("nosuch"), lambda: solve(_box_qp(), "nosuch")):
        with pytest.raises(SolverNotAvailableError, match=r"unknown solver 'nosuch'.*daqp"):
            call()


def test_transformer_mpc_takes_an_upper_case_solver() -> None:
    from tmpc.control.loop import PipelineConfig, TransformerMPC
    from tmpc.learn.predictor import KeepAllPredictor

    robot = tmpc.robots.load("upkie")
    predictor = KeepAllPredictor(robot.qp.n_params, robot.qp.m)
    theta = robot.sample(1, seed=3)[0]
    expected = solve(robot.qp.instantiate(theta), "daqp").x
    for pipeline in (
        TransformerMPC(robot.qp, predictor, solver="DAQP"),
        TransformerMPC(robot.qp, predictor, config=PipelineConfig(solver="DAQP")),
    ):
        assert pipeline.adapter.name == "daqp"
        np.testing.assert_allclose(pipeline.solve(theta).x, expected, atol=1e-8)
        assert pipeline.solve_full(theta).solver == "daqp"


def test_settings_keep_the_canonical_solver_names() -> None:
    from tmpc.datasets.spec import GenerationConfig
    from tmpc.experiments.accounting import AccountingSettings
    from tmpc.experiments.closed_loop import ClosedLoopSettings
    from tmpc.experiments.conformance import SolversSettings
    from tmpc.experiments.sweep_setup import SweepSettings

    generation = GenerationConfig(solver="DAQP", fallback_solvers=("PIQP", "ProxQP"))
    assert (generation.solver, generation.fallback_solvers) == ("daqp", ("piqp", "proxqp"))
    generation.check_solvers()  # installed under their canonical names
    assert SweepSettings(solvers=("DAQP", "HiGHS")).solvers == ("daqp", "highs")
    assert AccountingSettings(solvers=("QPOASES",)).solvers == ("qpoases",)
    assert SolversSettings(solvers=("DAQP",)).solvers == ("daqp",)
    assert ClosedLoopSettings(solver="DAQP").solver == "daqp"


def test_tmpc_data_takes_an_upper_case_solver(tmp_path: Path) -> None:
    out = tmp_path / "upkie"
    status = main(
        ["data", "--robot", "upkie", "--n", "20", "--chunk-size", "20", "--solver", "DAQP",
         "--fallback-solvers", "", "--workers", "1", "--out", str(out), "--quiet"]
    )  # fmt: skip
    assert status == 0
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["generation"]["solver"] == "daqp"
