"""The stages of the reproduction (``tmpc reproduce``) and how their settings are built.

:data:`STAGES` is the fixed sequence :mod:`tmpc.cli.reproduce` runs; each
:class:`Stage` turns its config section (plus the top-level ``robots`` and
``protocols``) into the settings of its ``tmpc`` command, with the output
paths the reproduction fixes. :func:`plan` checks every stage's settings
before anything runs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tmpc.cli.commands import COMMANDS
from tmpc.config import from_dict
from tmpc.errors import ConfigError
from tmpc.robots import ROBOTS

__all__ = ["CONFIG_KEYS", "STAGES", "Invocation", "Stage", "plan", "protocols", "robots_of"]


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
            for robot in robots_of(config):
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
        defaults: dict[str, Any] = {"robots": robots_of(config)} if "robots" in names else {}
        if "protocols" in names:
            defaults["protocols"] = list(protocols(config))
        return from_dict(cls, {**defaults, **section, **fixed}, where=label)


def robots_of(config: dict[str, Any]) -> list[str]:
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
          lambda c: [p for r in robots_of(c) for q in protocols(c)
                     for p in (f"datasets/{q}/{r}/card.json", f"results/datasets/{q}/{r}.json")],
          per_robot=True, per_robot_keys=("n",), per_protocol=True, protocol_settings=True),
    Stage("train", ("train",), ("data",),
          lambda o, r, p: {"robot": r, "model": "all", "data": o / "datasets" / p / r,
                           "out": o / "models" / p / r, "results": o / "results"},
          lambda c: ["results/accuracy.csv"] + [f"models/{q}/{r}" for r in robots_of(c)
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
          lambda c: ["results/closed_loop.csv", "results/closed_loop_signals.csv"]),
    Stage("accounting", ("bench", "accounting"), ("data", "train"),
          lambda o, r, p: {"data_dir": o / "datasets", "model_dir": o / "models",
                           "out": o / "results", "quiet": True},
          lambda c: ["results/accounting.csv"]),
    Stage("step", ("bench", "step"), ("data", "train"),
          lambda o, r, p: {"data_dir": o / "datasets", "model_dir": o / "models",
                           "out": o / "results", "quiet": True},
          lambda c: ["results/step.csv"]),
    Stage("nmpc", ("bench", "nmpc"), (),
          lambda o, r, p: {"out": o / "results" / "nmpc.csv", "figures": o / "figures",
                           "work": o / "runs" / "nmpc", "quiet": True},
          lambda c: ["results/nmpc.csv"]),
    Stage("figures", ("figures",),
          ("train", "inference", "solvers", "sweep", "closedloop", "accounting", "step", "nmpc"),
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
