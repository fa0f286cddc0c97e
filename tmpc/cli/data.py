"""``tmpc data``: generate (or resume) a dataset of certified MPC solutions.

::

    tmpc data --robot crazyflie --n 20000 --seed 0 --out data/crazyflie
    tmpc data --robot upkie --override horizon=30 --sampler closed_loop --out data/upkie_cl
    tmpc data --robot atlas --scheduler tcp://10.0.0.5:8786     # on a Dask cluster
    tmpc data --config configs/data_crazyflie.yaml --workers 2

A ``--config`` YAML file holds ``robot``, ``robot_config`` (a mapping of the
robot's config fields) and any :class:`tmpc.datasets.generate.GenerationConfig` field
(``n``, ``seed``, ``sampler``, ``solver``, ``fallback_solvers``,
``chunk_size``, ``tolerances``, ``episode_steps``); command-line options win
over the file, and ``--override key=value`` over ``robot_config``. Rerunning
the same command resumes an interrupted run; see :mod:`tmpc.datasets.generate`.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tmpc.config import from_dict, load_yaml, parse_override
from tmpc.datasets.generate import GenerationReport, generate
from tmpc.datasets.spec import GenerationConfig, RobotSpec
from tmpc.errors import ConfigError
from tmpc.qp.certificate import PROFILES

__all__ = ["add_arguments", "build_request", "copy_card", "run"]

#: CLI option (argparse dest) → GenerationConfig field.
_GENERATION_OPTIONS = (
    "n",
    "seed",
    "sampler",
    "solver",
    "fallback_solvers",
    "chunk_size",
    "tolerances",
    "episode_steps",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``tmpc data``."""
    defaults = GenerationConfig()
    add = parser.add_argument
    add("--robot", help="upkie, crazyflie, atlas, or an importable 'module:factory'")
    add("--out", type=Path, help="dataset folder (default: data/ROBOT); rerun to resume")
    add("--n", type=int, help=f"number of instances (default {defaults.n})")
    add("--seed", type=int, help=f"master seed (default {defaults.seed})")
    add("--sampler", choices=("random", "closed_loop"), help="θ source (default random)")
    add("--solver", help=f"first solver (default {defaults.solver})")
    add(
        "--fallback-solvers",
        help="comma-separated solvers tried when an answer does not certify "
        f"(default {','.join(defaults.fallback_solvers)}; '' for none)",
    )
    add("--chunk-size", type=int, help=f"instances per chunk (default {defaults.chunk_size})")
    add("--tolerances", choices=tuple(PROFILES), help="certification profile (default default)")
    add("--episode-steps", type=int, help="closed-loop sampler: steps per episode")
    add("--workers", type=int, help="local worker processes (default: all CPU cores)")
    add("--scheduler", help="Dask scheduler address (e.g. tcp://host:8786): run chunks there")
    add(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="robot config field, repeatable (e.g. horizon=20)",
    )
    add("--config", type=Path, help="YAML file with robot, robot_config and generation fields")
    add(
        "--card-copy",
        type=Path,
        metavar="FOLDER",
        help="also write the dataset card as FOLDER/ROBOT.json and .md (datasets are not "
        "committed; their cards are, e.g. under results/datasets)",
    )
    add("--quiet", action="store_true", help="no progress bar and no summary")


def build_request(args: argparse.Namespace) -> tuple[RobotSpec, GenerationConfig, Path]:
    """The robot spec, generation config and output folder the options ask for."""
    values: dict[str, Any] = dict(load_yaml(args.config)) if args.config else {}
    robot = args.robot or values.pop("robot", None)
    values.pop("robot", None)
    if not robot or not isinstance(robot, str):
        raise ConfigError(
            "tmpc data needs a robot: --robot upkie|crazyflie|atlas (or `robot:` in --config)"
        )
    robot_config = values.pop("robot_config", None) or {}
    if not isinstance(robot_config, Mapping):
        raise ConfigError(f"{args.config}: robot_config must be a mapping of config fields")
    overrides = dict(robot_config)
    for text in args.override:
        key, value = parse_override(text)
        overrides[key] = value
    for option in _GENERATION_OPTIONS:
        value = getattr(args, option, None)
        if value is not None:
            values[option] = value
    if isinstance(values.get("fallback_solvers"), str):
        text = values["fallback_solvers"]
        values["fallback_solvers"] = [s.strip() for s in text.split(",") if s.strip()]
    config = from_dict(GenerationConfig, values, where=str(args.config or "tmpc data"))
    if args.out is None and ":" in robot:
        raise ConfigError(f"give --out for the robot factory {robot!r}")
    out = args.out if args.out is not None else Path("data") / robot
    return RobotSpec(robot, overrides), config, out


def run(args: argparse.Namespace) -> int:
    """Run ``tmpc data``; returns the exit status."""
    spec, config, out = build_request(args)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    report = generate(
        spec, out, config, workers=workers, scheduler=args.scheduler, quiet=args.quiet
    )
    if args.card_copy is not None:
        copy_card(report, args.card_copy)
    if not args.quiet:
        print(summary(report))
    return 0


def copy_card(report: GenerationReport, folder: Path) -> None:
    """Write the dataset's card as ``folder/<robot>.json`` and ``folder/<robot>.md``."""
    import json

    from tmpc.datasets.card import card_markdown

    folder.mkdir(parents=True, exist_ok=True)
    name = str(report.card["robot"])
    (folder / f"{name}.json").write_text(json.dumps(report.card, indent=2, default=str) + "\n")
    (folder / f"{name}.md").write_text(card_markdown(report.card))


def summary(report: GenerationReport) -> str:
    """A few lines on what ``tmpc data`` wrote."""
    card = report.card
    a = card["active_sets"]
    lines = [
        f"{card['robot']}: {report.stored} certified instances stored, {report.failed} failed "
        f"(not stored), {report.chunks_written} chunks written, {report.chunks_reused} reused, "
        f"{report.wall_time:.1f} s -> {report.folder}",
    ]
    if a.get("instances"):
        lines.append(
            f"  active sets: {100 * a['fraction_empty']:.1f} % empty, mean {a['mean_active']:.2f}"
            f" / max {a['max_active']} of {a['rows']} rows active, "
            f"{a['distinct_active_sets']} distinct; card: {report.folder / 'card.md'}"
        )
    return "\n".join(lines)
