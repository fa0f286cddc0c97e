"""The set-up installs what produced the committed results: the lock, its use, the docs."""

from __future__ import annotations

import json
import re

import pytest

from tmpc.config import REPO_ROOT
from tmpc.provenance import PACKAGES

tomllib = pytest.importorskip("tomllib", reason="reading pyproject.toml needs Python >= 3.11")

LOCK = REPO_ROOT / "constraints.txt"
RECORDS = sorted((REPO_ROOT / "results").glob("*_run/run.json")) + sorted(
    (REPO_ROOT / "results").glob("*.run.json")
)


def locked() -> dict[str, str]:
    """``constraints.txt`` as {normalised name: version}."""
    pins = {}
    for line in LOCK.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, version = line.split("==")
            pins[_normal(name)] = version
    return pins


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _bare(version: str) -> str:
    """A version without its local label (``2.13.0+cpu`` → ``2.13.0``)."""
    return version.split("+", 1)[0]


def test_the_lock_pins_every_recorded_package_at_the_recorded_version() -> None:
    pins = locked()
    assert RECORDS, "no run.json under results/"
    for record in RECORDS:
        packages = json.loads(record.read_text(encoding="utf-8"))["packages"]
        for name, version in packages.items():
            if name == "tmpc":
                continue
            assert _bare(pins[_normal(name)]) == _bare(version), (record.name, name)
    assert {_normal(p) for p in PACKAGES if p != "tmpc"} <= set(pins)


def test_every_dependency_and_tool_is_locked_exactly() -> None:
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    pins = locked()
    wanted = [
        *project["project"]["dependencies"],
        *project["project"]["optional-dependencies"]["dev"],
    ]
    for requirement in wanted:
        name = _normal(re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0])
        assert name in pins, f"{name} is not in constraints.txt"
    for tool in ("mypy", "ruff", "pytest", "highspy"):
        assert tool in pins
    build = project["build-system"]["requires"]
    assert all(re.fullmatch(r"[A-Za-z0-9_.-]+==[0-9][^,;]*", item) for item in build), build


@pytest.mark.parametrize("where", ["README.md", ".ci/run"])
def test_the_set_up_command_installs_through_the_lock(where: str) -> None:
    text = (REPO_ROOT / where).read_text(encoding="utf-8")
    installs = [line for line in text.splitlines() if re.search(r"pip install .*-e", line)]
    assert installs, f"no set-up command in {where}"
    assert all("-c constraints.txt" in line for line in installs), installs


def test_the_readme_says_how_to_get_the_cpu_build_of_torch() -> None:
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    assert "--extra-index-url https://download.pytorch.org/whl/cpu" in text
    assert "CUDA build" in text
    assert "pinned to the CPU build 2.13.0" not in text  # the old, untrue sentence
