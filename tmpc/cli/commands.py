"""The ``tmpc`` entry points: one frozen settings dataclass and one ``run(settings)`` each.

Every entry point is filled the same way (:meth:`Command.settings_from_args`):
the dataclass's defaults, then a YAML file of its fields (``--settings FILE``),
then the command-line options, one per field, generated from the dataclass
(:func:`tmpc.config.add_dataclass_arguments`; ``tmpc COMMAND --help`` lists
them with each field's documentation). ``./reproduce.sh`` builds the same
dataclasses from the sections of its config (:mod:`tmpc.cli.reproduce`).
Unknown fields and values of the wrong type raise :class:`~tmpc.errors.ConfigError`
naming the field and the known ones.

=======================  =====================================================================
command                  settings
=======================  =====================================================================
``tmpc data``            :class:`tmpc.cli.data.DataSettings`
``tmpc train``           :class:`tmpc.cli.train.TrainSettings`
``tmpc bench solvers``   :class:`tmpc.experiments.conformance.SolversSettings`
``tmpc bench inference`` :class:`tmpc.experiments.inference.InferenceSettings`
``tmpc bench sweep``     :class:`tmpc.experiments.sweep_setup.SweepSettings`
``tmpc bench accounting`` :class:`tmpc.experiments.accounting.AccountingSettings`
``tmpc bench step``      :class:`tmpc.experiments.step_bench.StepSettings`
``tmpc bench closedloop`` :class:`tmpc.experiments.closed_loop.ClosedLoopSettings`
``tmpc bench nmpc``      :class:`tmpc.experiments.nmpc.NMPCBenchSettings`
``tmpc figures``         :class:`tmpc.cli.publish.FiguresSettings`
``tmpc report``          :class:`tmpc.cli.publish.ReportSettings`
``tmpc reproduce``       :class:`tmpc.cli.reproduce.ReproduceSettings`
=======================  =====================================================================

A command's module is imported only when it runs, so ``tmpc data`` does not
pay for PyTorch and a broken optional part does not break the others.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tmpc.config import add_dataclass_arguments, dataclass_from_args, load_yaml

__all__ = ["COMMANDS", "Command"]


@dataclass(frozen=True)
class Command:
    """One ``tmpc`` entry point.

    Attributes
    ----------
    module:
        Module holding the settings dataclass and the run function (imported when used).
    settings:
        Name of the frozen settings dataclass in ``module``.
    help:
        One-line description (``tmpc --help``).
    run:
        Name of the function ``run(settings) -> int`` (the exit status) in ``module``.
    aliases:
        Field → further option spellings, kept for compatibility (``--n`` for
        ``n_instances``).
    settings_flags:
        Options naming a YAML file of settings fields: ``--settings`` and, where
        it always meant that, ``--config``.
    """

    module: str
    settings: str
    help: str
    run: str = "run"
    aliases: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    settings_flags: tuple[str, ...] = ("--settings",)

    def settings_class(self) -> type:
        """The settings dataclass (imports its module)."""
        return getattr(importlib.import_module(self.module), self.settings)

    def runner(self) -> Callable[[Any], int]:
        """The function that runs the settings."""
        return getattr(importlib.import_module(self.module), self.run)

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """The settings-file option and one option per settings field."""
        parser.add_argument(
            *self.settings_flags,
            dest="settings_file",
            type=Path,
            metavar="YAML",
            help="YAML file of the settings fields below (options given on the command line win)",
        )
        add_dataclass_arguments(parser, self.settings_class(), self.aliases)

    def settings_from_args(self, args: argparse.Namespace) -> Any:
        """Defaults, then the settings file, then the options given."""
        path = getattr(args, "settings_file", None)
        values = load_yaml(path) if path is not None else {}
        label = str(path) if path is not None else f"{self.settings} (command line)"
        return dataclass_from_args(self.settings_class(), args, values, where=label)


_MODELS = {"model_dir": ("--models",)}
_DATA = {"data_dir": ("--data",)}

#: Command words → entry point, in the order of the pipeline.
COMMANDS: dict[tuple[str, ...], Command] = {
    ("data",): Command(
        "tmpc.cli.data",
        "DataSettings",
        "sample θ, solve and certify, write a dataset",
        aliases={"robot_config": ("--override",)},
        settings_flags=("--settings", "--config"),
    ),
    ("train",): Command(
        "tmpc.cli.train",
        "TrainSettings",
        "train an active-set / warm-start model or a baseline",
    ),
    ("bench", "solvers"): Command(
        "tmpc.experiments.conformance",
        "SolversSettings",
        "the 62 qpbenchmark MPC problems with every solver",
    ),
    ("bench", "inference"): Command(
        "tmpc.experiments.inference",
        "InferenceSettings",
        "latency of the deployed predictors",
        aliases={**_MODELS, **_DATA},
    ),
    ("bench", "sweep"): Command(
        "tmpc.experiments.sweep",
        "SweepSettings",
        "7 solvers x 3 robots: full vs TransformerMPC",
        aliases={"n_instances": ("--n",), **_MODELS, **_DATA},
        settings_flags=("--settings", "--config"),
    ),
    ("bench", "accounting"): Command(
        "tmpc.experiments.accounting",
        "AccountingSettings",
        "the paper's accounting (solver time only) on the condensed and sparse QP, with the oracle",
        aliases={"n_instances": ("--n",), **_MODELS, **_DATA},
    ),
    ("bench", "step"): Command(
        "tmpc.experiments.step_bench",
        "StepSettings",
        "one certified MPC step: tmpc vs lean hot-started DAQP, qpOASES, TinyMPC",
        aliases={"n_instances": ("--n",), **_MODELS, **_DATA},
    ),
    ("bench", "closedloop"): Command(
        "tmpc.experiments.closed_loop",
        "ClosedLoopSettings",
        "closed loops of full MPC vs TransformerMPC",
        aliases=_MODELS,
    ),
    ("bench", "nmpc"): Command(
        "tmpc.experiments.nmpc",
        "NMPCBenchSettings",
        "nonlinear MPC among K obstacles: full, reduced, merged",
    ),
    ("figures",): Command(
        "tmpc.cli.publish",
        "FiguresSettings",
        "draw the paper's figures from the result CSVs",
        run="run_figures",
    ),
    ("report",): Command(
        "tmpc.cli.publish",
        "ReportSettings",
        "write paper/report.md from the result CSVs",
        run="run_report",
    ),
    ("notebooks",): Command(
        "tmpc.outputs.notebooks",
        "NotebooksSettings",
        "re-execute the notebooks (--execute writes their outputs, --check only runs them)",
    ),
    ("reproduce",): Command(
        "tmpc.cli.reproduce",
        "ReproduceSettings",
        "every dataset, model, CSV, figure and the report",
    ),
}
