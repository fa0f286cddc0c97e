"""``tmpc train``: train Π^c, Π^w or a baseline on a dataset; write the accuracy table.

::

    tmpc train --robot crazyflie --model transformer --data datasets/iid/crazyflie \
        --out models/iid/crazyflie
    tmpc train --robot atlas --model all           # Π^c, Π^w, 5 baselines, 2 naive predictors

Each model goes to its own folder ``<out>/<model>/`` (weights, configs, robot,
dataset fingerprint, metrics, ``run.json``; :mod:`tmpc.learn.checkpoint`).
The test-split metrics of every active-set model are merged into
``<results>/accuracy.csv`` (one row per robot, model and threshold kind,
:mod:`tmpc.learn.metrics`), with the provenance in
``<results>/accuracy.run.json``. This is the command the reproduction script
runs per robot (``--model all``). Same data, config and ``--seed``: same
weights and the same table.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tmpc.config import apply_overrides, from_dict, load_yaml, to_dict
from tmpc.errors import ConfigError, DataNotFoundError
from tmpc.learn.training.settings import MODELS, ModelsConfig, default_config, merge_fields

__all__ = ["TrainSettings", "load_config", "run", "train_robot", "up_to_date"]


@dataclass(frozen=True)
class TrainSettings:
    """Settings of ``tmpc train``.

    Attributes
    ----------
    robot:
        ``upkie``, ``crazyflie`` or ``atlas`` (the robot of the dataset).
    model:
        One of :data:`~tmpc.learn.training.settings.MODELS`, a comma-separated
        list, or ``all`` (Π^c, Π^w, the five baselines and the naive predictors).
    data:
        Dataset folder (default ``datasets/iid/<robot>``).
    out:
        Models folder, one sub-folder per model (default ``models/<protocol>/<robot>``,
        the protocol of the dataset: ``iid`` or ``closed_loop``).
    results:
        Folder of ``accuracy.csv`` and ``accuracy.run.json`` (default: the models
        folder ``out``, so that training your own model never rewrites the
        repository's committed ``results/``; the reproduction passes
        ``results/`` explicitly).
    seed:
        Training seed (same data, config and seed: same weights).
    epochs:
        Maximum epochs of both transformers (default: the config's), > 0.
    config:
        YAML file with :class:`~tmpc.learn.training.settings.ModelsConfig` fields
        (merged into the robot's defaults).
    device:
        ``auto`` (CUDA when present), ``cpu`` or ``cuda[:i]``.
    quiet:
        No progress bars.
    retrain:
        Train every model again, even one whose folder is up to date.
    """

    robot: str
    model: str = "transformer"
    data: Path | None = None
    out: Path | None = None
    results: Path | None = None
    seed: int = 0
    epochs: int | None = None
    config: Path | None = None
    device: str = "auto"
    quiet: bool = False
    retrain: bool = False


def load_config(
    path: Path | None, epochs: int | None = None, robot: str | None = None
) -> ModelsConfig:
    """The robot's default :class:`ModelsConfig` updated by a YAML file, epochs overridden.

    The YAML file may set any subset of the fields (nested mappings are merged
    into the defaults of :func:`tmpc.learn.training.suite.default_config`).
    """
    values = to_dict(default_config(robot))
    if path is not None:
        values = merge_fields(values, load_yaml(path))
    config = from_dict(ModelsConfig, values)
    if epochs is not None:
        if epochs <= 0:
            raise ConfigError(f"--epochs must be positive, got {epochs}")
        config = apply_overrides(
            config,
            {
                "classifier_training": apply_overrides(
                    config.classifier_training, {"epochs": epochs}
                ),
                "warm_start_training": apply_overrides(
                    config.warm_start_training, {"epochs": epochs}
                ),
            },
        )
    return config


def _models(text: str) -> list[str]:
    names = list(MODELS) if text == "all" else [m.strip() for m in text.split(",") if m.strip()]
    unknown = [m for m in names if m not in MODELS]
    if unknown or not names:
        raise ConfigError(
            f"unknown model(s) {', '.join(unknown) or text!r}; choose from {', '.join(MODELS)} "
            "or all"
        )
    return names


def _summary(meta: dict[str, Any]) -> str:
    name, seconds = f"{meta['robot']} {meta['name']}", meta.get("training_seconds", 0.0)
    test = meta["metrics"]["test"]
    if meta["kind"] == "warmstart":
        return (
            f"{name}: relative error {100 * test['relative_error_median']:.2f} % (median), "
            f"max violation {test['max_violation_median']:.3g} (median), {seconds:.0f} s"
        )
    fixed, cov = test["0.5"], test["coverage"]
    return (
        f"{name}: exact {100 * fixed['exact_accuracy']:.1f} % (threshold 0.5) | coverage "
        f"{100 * cov['coverage']:.2f} % at reduction {100 * cov['reduction']:.1f} % "
        f"(threshold {cov['threshold']:.3g}, exact {100 * cov['exact_accuracy']:.1f} %) | "
        f"{seconds:.0f} s"
    )


#: The models that read θ as tokens (their folders depend on the robot's tokens too).
_TOKEN_MODELS = ("transformer", "warmstart")


def _structure(spec: Any, name: str) -> Any:
    """The part of a problem spec model ``name`` depends on (plain JSON values)."""
    if not isinstance(spec, dict):
        return spec
    plain = json.loads(json.dumps(spec))
    return plain if name in _TOKEN_MODELS else {k: v for k, v in plain.items() if k != "tokens"}


def up_to_date(
    folder: Path,
    name: str,
    fingerprint: str,
    config: ModelsConfig,
    seed: int,
    spec: dict[str, Any] | None = None,
) -> dict[str, Any] | None:
    """``model.json`` of ``folder`` when it holds model ``name`` trained as asked, else None.

    A folder is up to date when its files match their checksums and it records
    the same model, dataset fingerprint, seed, split seed and training config
    (in ``run.json``), and — given ``spec`` (:meth:`ProblemSpec.to_dict`) — the
    same problem structure (rows; tokens too for the transformers, e.g. after a
    robot's tokens changed).
    This is what lets an interrupted ``tmpc train --model all`` resume without
    training the finished models again; a changed config, dataset or problem
    structure retrains. A corrupt folder is retrained, never trusted.
    """
    from tmpc.errors import TmpcError
    from tmpc.learn.checkpoint import read_model_json

    if not (folder / "model.json").exists() or not (folder / "run.json").exists():
        return None
    try:
        meta = read_model_json(folder)
        run = json.loads((folder / "run.json").read_text())
    except (TmpcError, ValueError, UnicodeDecodeError):
        return None
    wanted = json.loads(json.dumps(to_dict(config), default=str))
    same = (
        meta.get("name") == name
        and meta.get("dataset_fingerprint") == fingerprint
        and meta.get("seed") == seed
        and meta.get("split_seed") == config.split_seed
        and isinstance(run, dict)
        and run.get("config") == wanted
        and (spec is None or _structure(meta.get("spec"), name) == _structure(spec, name))
    )
    return meta if same else None


def train_robot(
    robot: str,
    models: list[str],
    data: Path,
    out: Path,
    results: Path | None,
    config: ModelsConfig,
    seed: int = 0,
    device: str = "auto",
    progress: bool = True,
    retrain: bool = False,
) -> list[dict[str, Any]]:
    """Train ``models`` on the dataset ``data``; save under ``out``; merge the accuracy CSV.

    A model whose folder is already :func:`up_to_date` is reused unless
    ``retrain``. The CSV rows are scored by the saved (deployed) predictors on
    the test split (:mod:`tmpc.learn.training.evaluation`), with the ``previous_shifted``
    baseline for closed-loop data.
    """
    from tmpc.datasets.store import load_dataset
    from tmpc.learn.metrics import write_accuracy_csv
    from tmpc.learn.training.evaluation import model_rows, previous_shifted_rows
    from tmpc.learn.training.suite import train_model
    from tmpc.learn.training.training_data import TrainingData
    from tmpc.provenance import run_info

    dataset = load_dataset(data)
    if dataset.robot != robot:
        raise ConfigError(
            f"{data} holds a dataset of robot {dataset.robot!r}, not {robot!r}; pass --data "
            f"datasets/<protocol>/{robot} (e.g. datasets/closed_loop/{robot}) or --robot "
            f"{dataset.robot}"
        )
    training = TrainingData.build(dataset, split_seed=config.split_seed)
    metas = []
    for name in models:
        spec = training.spec.to_dict()
        meta = (
            None
            if retrain
            else up_to_date(out / name, name, dataset.fingerprint, config, seed, spec)
        )
        if meta is None:
            meta = train_model(
                name, training, config, seed=seed, out=out / name, device=device, progress=progress
            )
            print(_summary(meta), flush=True)
        else:
            print(f"{_summary(meta)} (up to date in {out / name}, reused)", flush=True)
        metas.append(meta)
        if results is not None and meta["kind"] != "warmstart":
            write_accuracy_csv(model_rows(meta, training, out / name), results / "accuracy.csv")
    if results is not None:
        write_accuracy_csv(previous_shifted_rows(training), results / "accuracy.csv")
        results.mkdir(parents=True, exist_ok=True)
        info = run_info(config, command="tmpc train", robot=robot, models=models, seed=seed)
        (results / "accuracy.run.json").write_text(json.dumps(info, indent=2, default=str) + "\n")
    return metas


def _require_dataset(data: Path, robot: str) -> None:
    """A :class:`DataNotFoundError` saying where datasets live, unless ``data`` holds one."""
    if not (data / "dataset.json").is_file():
        raise DataNotFoundError(
            f"no tmpc dataset in {data} (no dataset.json). Datasets live in "
            f"datasets/<protocol>/<robot>: make one with `tmpc data --robot {robot} --sampler "
            f"closed_loop` (writes datasets/closed_loop/{robot}, the paper's protocol) or "
            f"`--sampler random` (datasets/iid/{robot}), then train on it with "
            f"`tmpc train --robot {robot} --data datasets/closed_loop/{robot}`"
        )


def _protocol(data: Path) -> str:
    """The protocol of the dataset in ``data`` (from its ``dataset.json``)."""
    from tmpc.datasets.spec import protocol_of
    from tmpc.datasets.store import read_meta

    return protocol_of(read_meta(data).get("generation", {}).get("sampler", "random"))


def run(settings: TrainSettings) -> int:
    """Entry point of ``tmpc train``."""
    from tmpc.learn.training.fitting import resolve_device

    resolve_device(settings.device)  # a bad --device fails before the data is loaded
    config = load_config(settings.config, settings.epochs, settings.robot)
    data = settings.data or Path("datasets") / "iid" / settings.robot
    _require_dataset(data, settings.robot)
    out = settings.out or Path("models") / _protocol(data) / settings.robot
    train_robot(
        settings.robot,
        _models(settings.model),
        data,
        out,
        settings.results if settings.results is not None else out,
        config,
        seed=settings.seed,
        device=settings.device,
        progress=not settings.quiet,
        retrain=settings.retrain,
    )
    return 0
