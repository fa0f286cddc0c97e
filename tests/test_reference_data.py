"""The reference data ships in ``data/`` and is read through one setting."""

from __future__ import annotations

import subprocess

import pytest

from tmpc import config
from tmpc.config import DATA_DIR_ENV, DEFAULT_DATA_DIR, REPO_ROOT, data_dir, reference_file
from tmpc.errors import DataNotFoundError


def test_default_is_the_repository_data_folder(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(DATA_DIR_ENV, raising=False)
    assert data_dir() == REPO_ROOT / "data" == DEFAULT_DATA_DIR


@pytest.mark.parametrize("folder", ["atlas", "crazyflie", "mpc_qpbenchmark"])
def test_each_source_keeps_its_provenance(folder: str) -> None:
    assert (DEFAULT_DATA_DIR / folder / "PROVENANCE.md").is_file()


def test_qpbenchmark_license_and_notice_stay_beside_its_files() -> None:
    folder = DEFAULT_DATA_DIR / "mpc_qpbenchmark"
    assert (folder / "LICENSE").is_file() and (folder / "NOTICE").is_file()
    assert len(list(folder.glob("*.npz"))) == 62


def test_environment_variable_overrides(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path))
    assert data_dir() == tmp_path
    with pytest.raises(DataNotFoundError, match=DATA_DIR_ENV):
        reference_file("atlas", "atlas_dynamics.npz")


def test_install_without_clone_points_at_the_clone(
    monkeypatch: pytest.MonkeyPatch, tmp_path
) -> None:
    monkeypatch.delenv(DATA_DIR_ENV, raising=False)
    monkeypatch.setattr(config, "DEFAULT_DATA_DIR", tmp_path / "missing")
    with pytest.raises(DataNotFoundError, match="Clone the tmpc repository"):
        reference_file("atlas", "atlas_dynamics.npz")


def test_nothing_reads_from_beside_the_repository() -> None:
    files = subprocess.run(
        ["git", "ls-files"], cwd=REPO_ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    offenders = []
    for name in files:
        # data/ holds the sources' own texts; the changelog records history; this file the check
        if name.startswith("data/") or name in ("CHANGELOG.md", "tests/test_reference_data.py"):
            continue
        try:
            text = (REPO_ROOT / name).read_text()
        except (UnicodeDecodeError, IsADirectoryError, FileNotFoundError):
            continue
        if "../shared" in text or "shared/data" in text:
            offenders.append(name)
    assert offenders == []
