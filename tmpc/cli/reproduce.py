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

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tmpc.cli.commands import COMMANDS
from tmpc.config import REPO_ROOT, from_dict, load_yaml, to_dict
from tmpc.errors import ConfigError, TmpcError
from tmpc.robots import ROBOTS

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


@dataclass(frozen=True)
class Invocation:
    """One ``tmpc`` command of a stage, with its settings.

    Attributes
    ----------
    command:
        The command's words, a key of :data:`~tmpc.cli.commands.COMMANDS`.
    name:
        Stem of its settings file under ``<out>/.stages`` (one per invocation).
    settings:
        The command's settings dataclass.
    """

    command: tuple[str, ...]
    name: str
    settings: Any


#: Paths a stage fixes, from the output root, the robot and the protocol (None: one run
#: for all robots / all protocols).
Fixed = Callable[[Path, Any, Any], dict[str, Any]]


@dataclass(frozen=True)
class Stage:
    """One stage of the reproduction.

    Attributes
    ----------
    name:
        Stage name (also the config section it reads).
    command:
        The ``tmpc`` command it runs (a key of :data:`~tmpc.cli.commands.COMMANDS`).
    reads:
        Stages whose outputs it consumes (their keys enter its key).
    fixed:
        Settings the reproduction sets itself (output paths), from the output
        root and the robot.
    outputs:
        Paths (relative to the output folder) that must exist for a stamp to count.
    per_robot:
        Run the command once per robot (``fixed`` then receives the robot).
    per_robot_keys:
        Section keys that may be a mapping robot → value.
    per_protocol:
        Run the command once per robot and protocol (``fixed`` receives both); the
        protocol's entry of the config's ``protocols`` mapping is merged into the
        section when ``protocol_settings`` is set.
    protocol_settings:
        Merge the protocol's settings (``protocols: {name: {...}}``) into the section.
    """

    name: str
    command: tuple[str, ...]
    reads: tuple[str, ...]
    fixed: Fixed
    outputs: Callable[[dict[str, Any]], list[str]] = field(default=lambda config: [])
    per_robot: bool = False
    per_robot_keys: tuple[str, ...] = ()
    per_protocol: bool = False
    protocol_settings: bool = False

    def invocations(self, config: dict[str, Any], out: Path) -> list[Invocation]:
        """The commands of this stage, their settings built and checked."""
        section = config.get(self.name) or {}
        if not isinstance(section, Mapping):
            raise ConfigError(f"reproduction config: section {self.name} must be a mapping")
        if not self.per_robot:
            settings = self.settings(config, section, out, None, _headline(config))
            return [Invocation(self.command, self.name, settings)]
        runs = []
        for protocol in protocols(config) if self.per_protocol else [None]:
            for robot in _robots(config):
                values = dict(section)
                for key in self.per_robot_keys:
                    if isinstance(values.get(key), Mapping):
                        per_robot = values.pop(key)
                        values.update({key: per_robot[robot]} if robot in per_robot else {})
                if self.protocol_settings and protocol is not None:
                    values.update(protocols(config)[protocol])
                settings = self.settings(config, values, out, robot, protocol)
                name = "-".join(p for p in (self.name, protocol, robot) if p)
                runs.append(Invocation(self.command, name, settings))
        return runs

    def settings(
        self,
        config: dict[str, Any],
        section: Mapping[str, Any],
        out: Path,
        robot: str | None,
        protocol: str | None,
    ) -> Any:
        """The command's settings: the config's robots, then the section, then :attr:`fixed`."""
        cls = COMMANDS[self.command].settings_class()
        label = f"reproduction config, section {self.name}"
        fixed = self.fixed(out, robot, protocol)
        clash = sorted(set(section) & set(fixed))
        if clash:
            raise ConfigError(
                f"{label}: {', '.join(clash)} is set by the reproduction itself (outputs under "
                "--out); remove it from the section"
            )
        names = {f.name for f in dataclasses.fields(cls)}
        defaults: dict[str, Any] = {"robots": _robots(config)} if "robots" in names else {}
        if "protocols" in names:
            defaults["protocols"] = list(protocols(config))
        return from_dict(cls, {**defaults, **section, **fixed}, where=label)


def _robots(config: dict[str, Any]) -> list[str]:
    robots = config.get("robots", list(ROBOTS))
    if not isinstance(robots, list | tuple):
        raise ConfigError(f"reproduction config: robots must be a list, e.g. [{', '.join(ROBOTS)}]")
    return list(robots)


def protocols(config: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The config's ``protocols``: name → data settings (default: the i.i.d. protocol only).

    Each name is one of :data:`~tmpc.datasets.spec.PROTOCOLS`; its settings are
    ``tmpc data`` fields (``sampler`` must be the protocol's, and is filled in).
    """
    from tmpc.datasets.spec import PROTOCOLS

    given = config.get("protocols", {"iid": {}})
    if not isinstance(given, Mapping) or not given:
        raise ConfigError(
            "reproduction config: protocols must be a mapping, e.g. "
            "{closed_loop: {episode_steps: 50}, iid: {}}"
        )
    result = {}
    for name, values in given.items():
        if name not in PROTOCOLS:
            raise ConfigError(
                f"reproduction config: unknown protocol {name!r}; protocols: {', '.join(PROTOCOLS)}"
            )
        values = dict(values or {})
        if values.setdefault("sampler", PROTOCOLS[name]) != PROTOCOLS[name]:
            raise ConfigError(
                f"reproduction config: protocol {name} uses sampler {PROTOCOLS[name]!r}, "
                f"not {values['sampler']!r}"
            )
        result[str(name)] = values
    return result


def _headline(config: dict[str, Any]) -> str:
    """The protocol the single-protocol stages (inference, closed loop) use: the first
    of ``protocols`` (the paper's ``closed_loop`` in ``configs/paper.yaml``)."""
    return next(iter(protocols(config)))


def _report_paths(out: Path, robot: Any, protocol: Any) -> dict[str, Any]:
    readme = out / "README.md"
    return {"results": out / "results", "figures": out / "figures", "data": out / "datasets",
            "out": out / "paper" / "report.md",
            "readme": readme if readme.exists() else None}  # fmt: skip


STAGES: tuple[Stage, ...] = (
    Stage("data", ("data",), (),
          lambda o, r, p: {"robot": r, "out": o / "datasets" / p / r, "quiet": True,
                           "card_copy": o / "results" / "datasets" / p},
          lambda c: [p for r in _robots(c) for q in protocols(c)
                     for p in (f"datasets/{q}/{r}/card.json", f"results/datasets/{q}/{r}.json")],
          per_robot=True, per_robot_keys=("n",), per_protocol=True, protocol_settings=True),
    Stage("train", ("train",), ("data",),
          lambda o, r, p: {"robot": r, "model": "all", "data": o / "datasets" / p / r,
                           "out": o / "models" / p / r, "results": o / "results"},
          lambda c: ["results/accuracy.csv"] + [f"models/{q}/{r}" for r in _robots(c)
                                                for q in protocols(c)],
          per_robot=True, per_protocol=True),
    Stage("inference", ("bench", "inference"), ("train",),
          lambda o, r, p: {"model_dir": o / "models" / p, "data_dir": o / "datasets" / p,
                           "out": o / "results", "quiet": True},
          lambda c: ["results/inference.csv"]),
    Stage("solvers", ("bench", "solvers"), (),
          lambda o, r, p: {"out": o / "results", "quiet": True},
          lambda c: ["results/solvers.csv"]),
    Stage("sweep", ("bench", "sweep"), ("data", "train"),
          lambda o, r, p: {"data_dir": o / "datasets", "model_dir": o / "models",
                           "out": o / "results", "quiet": True},
          lambda c: ["results/sweep.csv", "results/speedups.csv"]),
    Stage("closedloop", ("bench", "closedloop"), ("train",),
          lambda o, r, p: {"model_dir": o / "models" / p, "out": o / "results"},
          lambda c: ["results/closed_loop.csv"]),
    Stage("nmpc", ("bench", "nmpc"), (),
          lambda o, r, p: {"out": o / "results" / "nmpc.csv", "figures": o / "figures",
                           "work": o / "runs" / "nmpc", "quiet": True},
          lambda c: ["results/nmpc.csv"]),
    Stage("figures", ("figures",), ("train", "inference", "solvers", "sweep", "closedloop", "nmpc"),
          lambda o, r, p: {"results": o / "results", "data": o / "datasets", "out": o / "figures"}),
    Stage("report", ("report",), ("figures",), _report_paths, lambda c: ["paper/report.md"]),
)  # fmt: skip

#: Top-level keys of a reproduction config besides the stage sections.
CONFIG_KEYS = ("mode", "robots", "protocols")


def plan(config: dict[str, Any], out: Path) -> dict[str, list[Invocation]]:
    """Every stage's invocations, their settings checked before anything runs."""
    known = (*CONFIG_KEYS, *(stage.name for stage in STAGES))
    unknown = sorted(set(config) - set(known))
    if unknown:
        raise ConfigError(
            f"reproduction config: unknown key(s) {', '.join(unknown)}; known keys: "
            + ", ".join(known)
        )
    return {stage.name: stage.invocations(config, out) for stage in STAGES}


def _stage_key(stage: Stage, config: dict[str, Any], keys: dict[str, str]) -> str:
    material = {
        "section": config.get(stage.name, {}),
        "robots": _robots(config),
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
