"""Report: whether the installed package versions are those recorded with the results.

Every results folder records the versions of :data:`tmpc.provenance.PACKAGES`
in its ``run.json`` (``results/*_run/run.json`` and ``results/*.run.json``,
key ``packages``). :func:`version_lines` compares each with the installed one
(:meth:`ReportContext.installed_versions`, injectable) by exact string: either
one sentence saying they are equal, or a table of those that differ and the
command that installs the locked ones (``constraints.txt``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from tmpc.outputs.report.context import ReportContext, table
from tmpc.provenance import PACKAGES

__all__ = ["INSTALL_LOCKED", "recorded_versions", "version_differences", "version_lines"]

#: The set-up command that installs the locked versions (the repository's lock file).
INSTALL_LOCKED = 'pip install -c constraints.txt -e ".[dev]"'
#: How ``package_versions`` writes a package that is not installed.
_MISSING = "missing"


def recorded_versions(ctx: ReportContext) -> dict[str, dict[str, str]]:
    """Run file (as the report names it) → its recorded package versions; files
    without a ``packages`` mapping are left out."""
    results = ctx.inputs.results
    paths = sorted(results.glob("*_run/run.json")) + sorted(results.glob("*.run.json"))
    found = {}
    for path in paths:
        name = path.parent.name if path.name == "run.json" else path.name
        info: dict[str, Any] = ctx.inputs.json(path.relative_to(results).as_posix()) or {}
        packages = info.get("packages")
        if isinstance(packages, Mapping) and packages:
            found[f"{ctx.shown(results)}/{name}"] = {str(k): str(v) for k, v in packages.items()}
    return found


def version_differences(
    recorded: Mapping[str, Mapping[str, str]], installed: Mapping[str, str]
) -> list[tuple[str, str, str, list[str]]]:
    """(package, recorded version, installed version, run files recording it) for every
    recorded version that is not the installed one; packages in :data:`PACKAGES` order."""
    by_version: dict[tuple[str, str], list[str]] = {}
    for source, packages in recorded.items():
        for package, version in packages.items():
            if version != installed.get(package, _MISSING):
                by_version.setdefault((package, version), []).append(source)
    order = {name: i for i, name in enumerate(PACKAGES)}
    keys = sorted(by_version, key=lambda key: (order.get(key[0], len(order)), key))
    return [(p, v, installed.get(p, _MISSING), by_version[(p, v)]) for p, v in keys]


def _shown(version: str) -> str:
    return "not installed" if version == _MISSING else version


def version_lines(ctx: ReportContext) -> list[str]:
    """The paragraph (and table) on the installed versions against the recorded ones."""
    recorded = recorded_versions(ctx)
    if not recorded:
        return [
            "**Package versions.** No `run.json` in the results records them, so this report "
            "cannot say whether the installed versions are those that produced its numbers.",
            "",
        ]
    differences = version_differences(recorded, ctx.installed_versions())
    names = {package for packages in recorded.values() for package in packages}
    if not differences:
        return [
            "**Package versions.** The installed versions equal those recorded with these "
            f"results ({len(names)} packages in {len(recorded)} `run.json` files).",
            "",
        ]
    rows = [
        [f"`{package}`", _shown(version), _shown(now),
         "every run file" if len(sources) == len(recorded) else ", ".join(sources)]
        for package, version, now, sources in differences
    ]  # fmt: skip
    count = len({package for package, *_ in differences})
    return [
        f"**Package versions.** The installed versions of {count} of the {len(names)} packages "
        f"differ from those recorded with these results (`run.json`), so the numbers may not "
        f"reproduce exactly. `{INSTALL_LOCKED}` installs the locked versions (the repository's "
        "lock file `constraints.txt`).",
        "",
        *table(["package", "recorded", "installed", "recorded in"], rows, "llll"),
    ]
