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
nmpc           ``tmpc bench nmpc``
figures        ``tmpc figures``
report         ``tmpc report``
=============  =====================================================================

A stage is skipped when its stamp (``<out>/.stages/<stage>.json``) records the
same key — a hash of the stage's config section and of the keys of the stages
it reads from — and its outputs exist; so a rerun after an interruption
resumes, and a changed config reruns what depends on it. ``--force STAGE``
reruns a stage (and, through the keys, everything after it that reads it).
The measured wall time is written to ``<out>/results/reproduce_time.json``
before the report stage, so the report can quote it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tmpc.config import REPO_ROOT, load_yaml
from tmpc.errors import ConfigError, TmpcError

__all__ = ["STAGES", "Stage", "add_arguments", "run"]


@dataclass(frozen=True)
class Stage:
    """One stage of the reproduction.

    Attributes
    ----------
    name:
        Stage name (also the config section it reads).
    reads:
        Stages whose outputs it consumes (their keys enter its key).
    commands:
        Builds the ``tmpc`` argument lists from the config and the output folder.
    outputs:
        Paths (relative to the output folder) that must exist for a stamp to count.
    """

    name: str
    reads: tuple[str, ...]
    commands: Callable[[dict[str, Any], Path], list[list[str]]]
    outputs: Callable[[dict[str, Any]], list[str]] = field(default=lambda config: [])


def _robots(config: dict[str, Any]) -> list[str]:
    return list(config.get("robots", ["upkie", "crazyflie", "atlas"]))


def _flags(options: dict[str, Any]) -> list[str]:
    """``{"n": 5, "quiet": True}`` → ``["--n", "5", "--quiet"]`` (lists become repeated values)."""
    argv: list[str] = []
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is True:
            argv.append(flag)
        elif value is False or value is None:
            continue
        elif isinstance(value, list | tuple):
            argv += [flag, *map(str, value)]
        else:
            argv += [flag, str(value)]
    return argv


def _data(config: dict[str, Any], out: Path) -> list[list[str]]:
    section = dict(config.get("data", {}))
    sizes = section.pop("n", {})
    return [
        ["data", "--robot", robot, "--out", str(out / "data" / robot), "--quiet",
         "--card-copy", str(out / "results" / "datasets"),
         *(["--n", str(sizes[robot])] if robot in sizes else []), *_flags(section)]
        for robot in _robots(config)
    ]  # fmt: skip


def _train(config: dict[str, Any], out: Path) -> list[list[str]]:
    section = dict(config.get("train", {}))
    return [
        ["train", "--robot", robot, "--model", "all", "--data", str(out / "data" / robot),
         "--out", str(out / "models" / robot), "--results", str(out / "results"),
         *_flags(section)]
        for robot in _robots(config)
    ]  # fmt: skip


def _inference(config: dict[str, Any], out: Path) -> list[list[str]]:
    section = dict(config.get("inference", {}))
    return [["bench", "inference", "--robots", ",".join(_robots(config)),
             "--models", str(out / "models"), "--data", str(out / "data"),
             "--out", str(out / "results"), "--quiet", *_flags(section)]]  # fmt: skip


def _solvers(config: dict[str, Any], out: Path) -> list[list[str]]:
    section = dict(config.get("solvers", {}))
    return [["bench", "solvers", "--out", str(out / "results"), "--quiet", *_flags(section)]]


def _closed_loop(config: dict[str, Any], out: Path) -> list[list[str]]:
    section = dict(config.get("closedloop", {}))
    return [["bench", "closedloop", "--robots", *_robots(config), "--models", str(out / "models"),
             "--out", str(out / "results"), *_flags(section)]]  # fmt: skip


def _nmpc(config: dict[str, Any], out: Path) -> list[list[str]]:
    section = dict(config.get("nmpc", {}))
    return [["bench", "nmpc", "--out", str(out / "results" / "nmpc.csv"),
             "--figures", str(out / "figures"), "--work", str(out / "runs" / "nmpc"),
             "--quiet", *_flags(section)]]  # fmt: skip


def _sweep(config: dict[str, Any], out: Path) -> list[list[str]]:
    section = {"robots": _robots(config), **config.get("sweep", {})}
    section.update(data_dir=str(out / "data"), model_dir=str(out / "models"))
    path = out / ".stages" / "sweep.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    import yaml

    path.write_text(yaml.safe_dump(section, sort_keys=True))
    return [["bench", "sweep", "--config", str(path), "--out", str(out / "results"), "--quiet"]]


def _figures(config: dict[str, Any], out: Path) -> list[list[str]]:
    return [["figures", "--results", str(out / "results"), "--data", str(out / "data"),
             "--out", str(out / "figures")]]  # fmt: skip


def _report(config: dict[str, Any], out: Path) -> list[list[str]]:
    readme = ["--readme", str(out / "README.md")] if (out / "README.md").exists() else []
    return [["report", "--results", str(out / "results"), "--figures", str(out / "figures"),
             "--data", str(out / "data"), "--out", str(out / "paper" / "report.md"),
             *readme]]  # fmt: skip


STAGES: tuple[Stage, ...] = (
    Stage("data", (), _data,
          lambda c: [p for r in _robots(c) for p in (f"data/{r}/card.json",
                                                     f"results/datasets/{r}.json")]),
    Stage("train", ("data",), _train,
          lambda c: ["results/accuracy.csv"] + [f"models/{r}" for r in _robots(c)]),
    Stage("inference", ("train",), _inference, lambda c: ["results/inference.csv"]),
    Stage("solvers", (), _solvers, lambda c: ["results/solvers.csv"]),
    Stage("sweep", ("data", "train"), _sweep,
          lambda c: ["results/sweep.csv", "results/speedups.csv"]),
    Stage("closedloop", ("train",), _closed_loop, lambda c: ["results/closed_loop.csv"]),
    Stage("nmpc", (), _nmpc, lambda c: ["results/nmpc.csv"]),
    Stage("figures", ("train", "inference", "solvers", "sweep", "closedloop", "nmpc"), _figures),
    Stage("report", ("figures",), _report, lambda c: ["paper/report.md"]),
)  # fmt: skip


def _stage_key(stage: Stage, config: dict[str, Any], keys: dict[str, str]) -> str:
    material = {
        "section": config.get(stage.name, {}),
        "robots": _robots(config),
        "reads": {name: keys.get(name, "") for name in stage.reads},
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True, default=str).encode()).hexdigest()[
        :16
    ]


#: Environment of the benchmark stages: one BLAS/OpenMP thread from the start (the
#: benchmarks also pin threads, but a library loaded later would escape the pin).
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _run_command(argv: list[str], log: Path) -> None:
    command = [sys.executable, "-m", "tmpc.cli.main", *argv]
    env = dict(os.environ)
    if argv[0] == "bench":
        env.update(SINGLE_THREAD_ENV)
    print("  $ tmpc " + " ".join(argv), flush=True)
    with log.open("a") as handle:
        handle.write("$ tmpc " + " ".join(argv) + "\n")
        handle.flush()
        result = subprocess.run(
            command, stdout=handle, stderr=subprocess.STDOUT, check=False, cwd=REPO_ROOT, env=env
        )
    if result.returncode != 0:
        tail = "\n".join(log.read_text().splitlines()[-25:])
        raise TmpcError(
            f"`tmpc {' '.join(argv)}` failed with exit code {result.returncode}; its output is "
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
        for argv in stage.commands(config, out):
            _run_command(argv, stamps / f"{stage.name}.log")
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI options of ``tmpc reproduce``."""
    parser.add_argument("--smoke", action="store_true", help="the reduced run CI does")
    parser.add_argument("--config", type=Path, help="YAML config (default: configs/paper.yaml)")
    parser.add_argument(
        "--out", type=Path, help="output root (default: the repository, or runs/smoke with --smoke)"
    )
    parser.add_argument(
        "--force",
        nargs="+",
        default=[],
        metavar="STAGE",
        help="rerun these stages even if up to date",
    )


def run(args: argparse.Namespace) -> int:
    """Entry point of ``tmpc reproduce``."""
    default = "smoke.yaml" if args.smoke else "paper.yaml"
    config_path = args.config or REPO_ROOT / "configs" / default
    config = load_yaml(config_path)
    config.setdefault("mode", "smoke" if args.smoke else "full")
    out = args.out or (REPO_ROOT / "runs" / "smoke" if args.smoke else REPO_ROOT)
    print(f"tmpc reproduce: config {config_path}, outputs under {out}", flush=True)
    seconds = run_stages(config, Path(out).resolve(), set(args.force))
    print(f"tmpc reproduce: finished in {seconds:.0f} s", flush=True)
    return 0
