"""``tmpc data``: generate (or resume) a dataset of certified MPC solutions.

::

    tmpc data --robot crazyflie --n 20000 --seed 0 --out datasets/iid/crazyflie
    tmpc data --robot upkie --override horizon=30 --sampler closed_loop \
        --out datasets/closed_loop/upkie_h30
    tmpc data --robot atlas --scheduler tcp://10.0.0.5:8786     # on a Dask cluster
    tmpc data --config configs/data_crazyflie.yaml --workers 2

The settings are :class:`DataSettings`: every
:class:`tmpc.datasets.spec.GenerationConfig` field (``n``, ``seed``,
``sampler``, ``solver``, ``fallback_solvers``, ``chunk_size``, ``tolerances``,
``episode_steps``) plus the robot, its config overrides and where and how to
run. A ``--config`` (or ``--settings``) YAML file holds any of them
(``robot_config`` a mapping of the robot's config fields); command-line
options win over the file, and ``--override key=value`` entries are merged
into its ``robot_config``. Rerunning the same command resumes an interrupted
run; see :mod:`tmpc.datasets.generate`.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tmpc.datasets.generate import GenerationReport, generate
from tmpc.datasets.spec import GenerationConfig, RobotSpec
from tmpc.errors import ConfigError

__all__ = ["DataSettings", "build_request", "copy_card", "run"]


@dataclass(frozen=True)
class DataSettings(GenerationConfig):
    """Settings of ``tmpc data``: the generation config, the robot, where and how to run.

    Attributes
    ----------
    robot:
        ``upkie``, ``crazyflie``, ``atlas``, or an importable ``module:factory``.
    robot_config:
        Robot config fields to override (``--override KEY=VALUE``, repeatable,
        e.g. ``horizon=20``; units those of the robot's config).
    out:
        Dataset folder (default ``datasets/<protocol>/<robot>``, the protocol
        ``iid`` for the random sampler and ``closed_loop`` for the closed-loop one);
        rerun to resume.
    workers:
        Local worker processes (default: all CPU cores).
    scheduler:
        Dask scheduler address (e.g. ``tcp://host:8786``): run the chunks there.
    card_copy:
        Also write the dataset card as ``<card_copy>/<robot>.json`` and ``.md``
        (datasets are not committed; their cards are, e.g. under ``results/datasets``).
    quiet:
        No progress bar and no summary.
    """

    robot: str | None = None
    robot_config: dict[str, Any] = field(default_factory=dict)
    out: Path | None = None
    workers: int | None = None
    scheduler: str | None = None
    card_copy: Path | None = None
    quiet: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.robot:
            raise ConfigError(
                "tmpc data needs a robot: --robot upkie|crazyflie|atlas (or `robot:` in --config)"
            )
        if self.out is None and ":" in self.robot:
            raise ConfigError(f"give --out for the robot factory {self.robot!r}")

    @property
    def generation(self) -> GenerationConfig:
        """The :class:`GenerationConfig` part (what the dataset's content depends on)."""
        names = [f.name for f in dataclasses.fields(GenerationConfig)]
        return GenerationConfig(**{name: getattr(self, name) for name in names})


def build_request(settings: DataSettings) -> tuple[RobotSpec, GenerationConfig, Path]:
    """The robot spec, generation config and output folder the settings ask for."""
    assert settings.robot is not None  # checked by DataSettings
    from tmpc.datasets.spec import protocol_of

    default = Path("datasets") / protocol_of(settings.sampler) / settings.robot
    out = settings.out if settings.out is not None else default
    return RobotSpec(settings.robot, dict(settings.robot_config)), settings.generation, out


def run(settings: DataSettings) -> int:
    """Run ``tmpc data``; returns the exit status."""
    spec, config, out = build_request(settings)
    workers = settings.workers if settings.workers is not None else (os.cpu_count() or 1)
    report = generate(
        spec, out, config, workers=workers, scheduler=settings.scheduler, quiet=settings.quiet
    )
    if settings.card_copy is not None:
        copy_card(report, settings.card_copy)
    if not settings.quiet:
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
