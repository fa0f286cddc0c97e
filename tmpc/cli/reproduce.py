"""``./reproduce.sh`` / ``tmpc reproduce``: every dataset, model, CSV, figure and the report.

The run is a fixed sequence of stages, each a list of ``tmpc`` commands run in
fresh processes (so that timings do not inherit another stage's threads or
caches), driven by a YAML config (``configs/paper.yaml`` by default,
``configs/smoke.yaml`` with ``--smoke``):

=============  =====================================================================
stage          what it runs
=============  =====================================================================
data           ``tmpc data`` per robot
train          ``tmpc train --model all`` per robot (transformers, baselines, accuracy)
inference      ``tmpc bench inference``
solvers        ``tmpc bench solvers`` (qpbenchmark conformance)
sweep          ``tmpc bench sweep`` (7 solvers × 3 robots)
closedloop     ``tmpc bench closedloop``
accounting     ``tmpc bench accounting`` (paper accounting, condensed and sparse forms)
step           ``tmpc bench step`` (the certified step against lean DAQP and the rest)
nmpc           ``tmpc bench nmpc``
figures        ``tmpc figures``
report         ``tmpc report``
=============  =====================================================================

Each stage builds the settings dataclass of its command
(:data:`tmpc.cli.commands.COMMANDS`) from its config section — every key of
the section is a field of those settings (``sweep:`` holds
:class:`~tmpc.experiments.sweep_setup.SweepSettings` fields), checked by
:func:`tmpc.config.from_dict` — and from the paths the reproduction fixes
(``<out>/data``, ``<out>/models``, ``<out>/results``, ...; a section may not
set those). The settings are written to ``<out>/.stages/<name>.yaml`` and the
command runs as ``tmpc <command> --settings <that file>``. The top-level
``robots`` is the default of every stage's robots, and ``data: n:`` may be a
mapping robot → number of instances.

A stage is skipped when its stamp (``<out>/.stages/<stage>.json``) records the
same key — a hash of the stage's config section and of the keys of the stages
it reads from — and its outputs exist; so a rerun after an interruption
resumes, and a changed config reruns what depends on it. ``--force STAGE``
reruns a stage (and, through the keys, everything after it that reads it).
The measured wall time is written to ``<out>/results/reproduce_time.json``
before the report stage, so the report can quote it.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tmpc.cli.reproduce_stages import STAGES, Invocation, Stage, plan, protocols, robots_of
from tmpc.config import REPO_ROOT, load_yaml, to_dict
from tmpc.errors import ConfigError, TmpcError

__all__ = ["STAGES", "Invocation", "ReproduceSettings", "Stage", "plan", "run", "run_stages"]


@dataclass(frozen=True)
class ReproduceSettings:
    """Settings of ``tmpc reproduce`` (``./reproduce.sh``).

    Attributes
    ----------
    smoke:
        The reduced run CI does (``configs/smoke.yaml``, outputs in ``runs/smoke``).
    config:
        YAML config of the stages (default ``configs/paper.yaml``, or
        ``configs/smoke.yaml`` with ``smoke``).
    out:
        Output root (default: the repository, or ``runs/smoke`` with ``smoke``).
    force:
        Stages to rerun even if up to date.
    """

    smoke: bool = False
    config: Path | None = None
    out: Path | None = None
    force: tuple[str, ...] = ()


def _stage_key(stage: Stage, config: dict[str, Any], keys: dict[str, str]) -> str:
    material = {
        "section": config.get(stage.name, {}),
        "robots": robots_of(config),
        **({"protocols": protocols(config)} if stage.per_protocol else {}),
        "reads": {name: keys.get(name, "") for name in stage.reads},
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True, default=str).encode()).hexdigest()[
        :16
    ]


#: Environment of the benchmark stages: one BLAS/OpenMP thread from the start (the
#: benchmarks also pin threads, but a library loaded later would escape the pin).
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _run_command(invocation: Invocation, log: Path) -> None:
    """Write the invocation's settings beside ``log`` and run ``tmpc <command> --settings``."""
    import yaml

    path = log.parent / f"{invocation.name}.yaml"
    text = yaml.safe_dump(to_dict(invocation.settings), sort_keys=False)
    path.write_text(text)
    words = [*invocation.command, "--settings", str(path)]
    env = dict(os.environ)
    if invocation.command[0] == "bench":
        env.update(SINGLE_THREAD_ENV)
    print("  $ tmpc " + " ".join(words), flush=True)
    with log.open("a") as handle:
        handle.write("$ tmpc " + " ".join(words) + "\n" + text)
        handle.flush()
        result = subprocess.run(
            [sys.executable, "-m", "tmpc.cli.main", *words],
            stdout=handle, stderr=subprocess.STDOUT, check=False, cwd=REPO_ROOT, env=env,
        )  # fmt: skip
    if result.returncode != 0:
        tail = "\n".join(log.read_text().splitlines()[-25:])
        raise TmpcError(
            f"`tmpc {' '.join(words)}` failed with exit code {result.returncode}; its output is "
            f"in {log}. Last lines:\n{tail}\nFix the cause and rerun: finished stages are skipped."
        )


def run_stages(config: dict[str, Any], out: Path, force: set[str]) -> float:
    """Run (or skip) every stage; returns the total wall time in seconds."""
    stamps = out / ".stages"
    stamps.mkdir(parents=True, exist_ok=True)
    (out / "results").mkdir(parents=True, exist_ok=True)
    unknown = force - {stage.name for stage in STAGES}
    if unknown:
        raise ConfigError(
            f"unknown stage(s) {', '.join(sorted(unknown))}; stages: "
            + ", ".join(stage.name for stage in STAGES)
        )
    invocations = plan(config, out)
    keys: dict[str, str] = {}
    start = time.perf_counter()
    for number, stage in enumerate(STAGES, 1):
        key = _stage_key(stage, config, keys)
        if stage.name in force:
            key += "-forced-" + str(time.time_ns())
        keys[stage.name] = key
        stamp = stamps / f"{stage.name}.json"
        outputs_exist = all((out / path).exists() for path in stage.outputs(config))
        if stamp.exists() and json.loads(stamp.read_text()).get("key") == key and outputs_exist:
            print(f"[{number}/{len(STAGES)}] {stage.name}: up to date, skipped", flush=True)
            continue
        if stage.name == "report":
            _write_time(out, time.perf_counter() - start, config)
        print(f"[{number}/{len(STAGES)}] {stage.name} ...", flush=True)
        stage_start = time.perf_counter()
        for invocation in invocations[stage.name]:
            _run_command(invocation, stamps / f"{stage.name}.log")
        seconds = time.perf_counter() - stage_start
        stamp.write_text(json.dumps({"key": key, "seconds": seconds}))
        print(
            f"[{number}/{len(STAGES)}] {stage.name}: done in {seconds:.0f} s "
            f"(total {time.perf_counter() - start:.0f} s)",
            flush=True,
        )
    return time.perf_counter() - start


def _write_time(out: Path, seconds: float, config: dict[str, Any]) -> None:
    stamps = out / ".stages"
    per_stage = {
        path.stem: json.loads(path.read_text()).get("seconds")
        for path in sorted(stamps.glob("*.json"))
    }
    record = {
        "seconds_this_invocation": seconds,
        "seconds": sum(v for v in per_stage.values() if v),
        "stages": per_stage,
        "mode": config.get("mode", "full"),
    }
    (out / "results" / "reproduce_time.json").write_text(json.dumps(record, indent=2) + "\n")


def run(settings: ReproduceSettings) -> int:
    """Entry point of ``tmpc reproduce``."""
    default = "smoke.yaml" if settings.smoke else "paper.yaml"
    config_path = settings.config or REPO_ROOT / "configs" / default
    config = load_yaml(config_path)
    config.setdefault("mode", "smoke" if settings.smoke else "full")
    out = settings.out or (REPO_ROOT / "runs" / "smoke" if settings.smoke else REPO_ROOT)
    print(f"tmpc reproduce: config {config_path}, outputs under {out}", flush=True)
    seconds = run_stages(config, Path(out).resolve(), set(settings.force))
    print(f"tmpc reproduce: finished in {seconds:.0f} s", flush=True)
    return 0


if __name__ == "__main__":  # ./reproduce.sh: its own usage, so a bad option lists the script's
    from tmpc.cli.main import script_main

    stages = "stages (for --force), in order: " + " ".join(stage.name for stage in STAGES)
    raise SystemExit(script_main(("reproduce",), "./reproduce.sh", epilog=stages))
