"""What every output folder records: config, git commit, versions, machine.

:func:`run_info` gathers it; :func:`write_run_info` writes ``run.json`` into a
results, dataset or model folder. Committed files carry no machine paths:
every path in a run record is written by :func:`portable_path` (relative to the
repository root when inside it, else only its last component), through
:func:`relative_paths`.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from tmpc.config import REPO_ROOT, to_dict

__all__ = [
    "PACKAGES",
    "cpu_model",
    "git_commit",
    "package_versions",
    "portable_path",
    "relative_paths",
    "run_info",
    "write_run_info",
]

#: Distributions whose versions every run records.
PACKAGES = (
    "tmpc",
    "numpy",
    "scipy",
    "torch",
    "qpsolvers",
    "daqp",
    "highspy",
    "ecos",
    "cvxopt",
    "piqp",
    "proxsuite",
    "cmeel-qpoases",
    "cvxpy",
    "scikit-learn",
    "pandas",
    "casadi",
    "tinympc",
)


def cpu_model() -> str:
    """The CPU model name (``/proc/cpuinfo``), or what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


#: Paths of generated outputs: a reproduction rewrites them while it runs (the
#: README's headline included), so their changes do not make the *code* of a
#: commit dirty.
OUTPUT_FOLDERS = ("results", "figures", "paper", "datasets", "models", "runs", "README.md")


def _git(*args: str) -> str:
    """The stripped standard output of ``git args`` run in the repository."""
    return subprocess.run(
        ["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, check=True, timeout=10
    ).stdout.strip()


def git_commit() -> str:
    """The repository's HEAD commit, with ``-dirty`` when tracked code has changes.

    Changes under :data:`OUTPUT_FOLDERS` (what the reproduction writes) are
    not counted.
    """
    try:
        commit = _git("rev-parse", "HEAD")
        excluded = [f":!{folder}" for folder in OUTPUT_FOLDERS]
        dirty = _git("status", "--porcelain", "--untracked-files=no", "--", ".", *excluded)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("-dirty" if dirty else "")


def package_versions() -> dict[str, str]:
    """Installed versions of :data:`PACKAGES` (``"missing"`` when absent)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "missing"
    return versions


def portable_path(path: Path | str, root: Path = REPO_ROOT) -> str:
    """``path`` as written into a committed file: never absolute.

    A relative path is kept as it is; an absolute one inside ``root`` (the
    repository by default) becomes relative to it; any other absolute path
    keeps only its last component (``/tmp/x/results`` → ``results``). POSIX
    separators throughout.
    """
    path = Path(path)
    if not path.is_absolute():
        return path.as_posix()
    resolved, base = path.resolve(), root.resolve()
    if resolved == base:
        return "."
    if resolved.is_relative_to(base):
        return resolved.relative_to(base).as_posix()
    return path.name or "."


def relative_paths(value: Any, root: Path = REPO_ROOT) -> Any:
    """``value`` with every path in it made portable (:func:`portable_path`).

    Recurses into mappings, lists and tuples (tuples become lists); a
    :class:`~pathlib.Path` or a string holding an absolute path is replaced,
    everything else is kept.
    """
    if isinstance(value, Path) or (isinstance(value, str) and os.path.isabs(value)):
        return portable_path(value, root)
    if isinstance(value, Mapping):
        return {key: relative_paths(item, root) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [relative_paths(item, root) for item in value]
    return value


def run_info(config: Any = None, **extra: Any) -> dict[str, Any]:
    """Config, commit, versions, CPU, cores, Python and date of this run.

    Paths in ``config`` and ``extra`` are written portably (:func:`relative_paths`).
    """
    info: dict[str, Any] = {
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "git_commit": git_commit(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": package_versions(),
    }
    if config is not None:
        info["config"] = relative_paths(to_dict(config) if not isinstance(config, dict) else config)
    info.update(relative_paths(extra))
    return info


def write_run_info(folder: Path | str, config: Any = None, **extra: Any) -> Path:
    """Write :func:`run_info` as ``folder/run.json``; returns the path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "run.json"
    path.write_text(json.dumps(run_info(config, **extra), indent=2, default=str) + "\n")
    return path
