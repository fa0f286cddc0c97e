"""What the benchmarks of the trained models share: robots, models folder, results folder.

Every ``tmpc bench …`` command has one frozen settings dataclass, in its
module (``*Settings``), filled from its defaults, a YAML file or section and
the command line (:mod:`tmpc.cli.commands`). Those of ``tmpc bench inference``,
``sweep`` and ``closedloop`` extend :class:`RobotBenchSettings`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tmpc.robots import ROBOTS

__all__ = ["RobotBenchSettings"]


@dataclass(frozen=True)
class RobotBenchSettings:
    """Settings shared by the benchmarks of the trained models.

    Attributes
    ----------
    robots:
        Robot names (:data:`tmpc.robots.ROBOTS`), in the order of the result rows.
    model_dir:
        Folder holding one ``tmpc train`` output per robot (``<model_dir>/<robot>``).
    out:
        Folder the result CSV and its run file are written into (created).
    """

    robots: tuple[str, ...] = ROBOTS
    model_dir: Path = Path("models")
    out: Path = Path("results")
