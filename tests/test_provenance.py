"""Committed files carry no machine path: run files, dataset cards (:mod:`tmpc.provenance`)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from report_fixtures import absolute_paths

from tmpc.config import REPO_ROOT
from tmpc.datasets.generate import generate
from tmpc.datasets.spec import GenerationConfig, RobotSpec
from tmpc.provenance import portable_path, relative_paths, write_run_info


def test_portable_path_is_never_absolute(tmp_path: Path) -> None:
    assert portable_path(REPO_ROOT / "datasets" / "iid" / "upkie") == "datasets/iid/upkie"
    assert portable_path(REPO_ROOT) == "."
    assert portable_path(tmp_path / "runs" / "results") == "results"  # outside: the name only
    assert portable_path(Path("datasets/closed_loop")) == "datasets/closed_loop"  # kept
    root = tmp_path / "clone"
    assert portable_path(root / "models" / "x", root) == "models/x"


def test_relative_paths_recurse_into_the_config(tmp_path: Path) -> None:
    config = {
        "out": str(REPO_ROOT / "results"),
        "nested": {"dirs": [tmp_path / "a", "relative/b"], "n": 3},
        "pair": (str(tmp_path / "c"), "tcp://host:8786"),
    }
    assert relative_paths(config) == {
        "out": "results",
        "nested": {"dirs": ["a", "relative/b"], "n": 3},
        "pair": ["c", "tcp://host:8786"],
    }


@dataclass(frozen=True)
class _Settings:
    data_dir: Path
    out: Path
    robots: tuple[str, ...] = ("upkie",)


def test_run_file_has_no_absolute_path(tmp_path: Path) -> None:
    settings = _Settings(REPO_ROOT / "datasets" / "closed_loop", tmp_path / "elsewhere" / "results")
    path = write_run_info(tmp_path / "sweep_run", settings, models=tmp_path / "models")
    text = path.read_text()
    assert not absolute_paths(text), absolute_paths(text)
    info = json.loads(text)
    assert info["config"]["data_dir"] == "datasets/closed_loop"
    assert info["config"]["out"] == "results" and info["models"] == "models"


def test_dataset_card_and_run_file_have_no_absolute_path(tmp_path: Path) -> None:
    folder = tmp_path / "datasets" / "iid" / "toy"
    config = GenerationConfig(n=30, chunk_size=15, fallback_solvers=())
    report = generate(RobotSpec("toy_robot:load"), folder, config, quiet=True)
    assert report.card["path"] == "toy"  # outside the repository: the folder's name
    for name in ("card.json", "card.md", "run.json"):
        text = (folder / name).read_text()
        assert str(tmp_path) not in text, name
        assert not absolute_paths(text), (name, absolute_paths(text))
