"""The sweep's settings and what one (robot, solver) block measures on.

:class:`SweepSettings` holds every setting of ``tmpc bench sweep``; its
:meth:`~SweepSettings.key` is what a stored block depends on. :func:`block_context`
selects the block's instances — the first ``n_instances`` of the dataset's test
split, with their certified optima — and builds the controllers every method
runs: the trained TransformerMPC, the oracle (true active sets), the analytic
path (the range-space kernel, for any predicted set: nothing is precomputed per
set), and, where the backend has a persistent workspace, its hot variants.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tmpc.config import to_dict
from tmpc.errors import ConfigError, DataNotFoundError
from tmpc.experiments.bench_settings import RobotBenchSettings
from tmpc.solvers import SOLVERS, solver_name

__all__ = [
    "PROTOCOL",
    "BlockContext",
    "SweepSettings",
    "block_context",
    "block_key",
    "load_test_split",
]

#: Version of the timing protocol; stored blocks of another version are re-measured.
#: 2: a pipeline row's breakdown is the median repeat's; ``full_hot`` starts from the
#: previous instance's workspace on every repeat. 3: the ``kkt_hot`` method. 4: wall time
#: around the user's call for every method (pipelines too); instances round-robin, repeats
#: as separate passes over the stream; hot methods start from their previous call.
#: 5: ``kkt``/``kkt_hot`` run the range-space kernel on any predicted set (no cached maps).
PROTOCOL = 5

#: Fields a stored block does not depend on (which blocks, where they go, what is printed).
_NOT_IN_KEY = ("robots", "solvers", "protocols", "out", "quiet")


@dataclass(frozen=True)
class SweepSettings(RobotBenchSettings):
    """Settings of ``tmpc bench sweep``.

    Attributes
    ----------
    solvers:
        Backend names.
    n_instances:
        Test-split instances per robot (the paper: 500).
    repeats:
        Timed passes over the instances (round-robin across methods, each instance
        once per pass); the median pass per (instance, method) is kept.
    warmup:
        Untimed instances solved with every method first (the last ones of the
        stream, so that the first timed instance follows its predecessor).
    protocols:
        Protocols measured (:data:`~tmpc.datasets.spec.PROTOCOLS`), each on its own
        datasets and models: ``<data_dir>/<protocol>/<robot>`` and
        ``<model_dir>/<protocol>/<robot>``. On closed-loop data the instances are
        whole test episodes, in time order.
    data_dir:
        Folder holding one dataset folder per protocol and robot
        (``<data_dir>/<protocol>/<robot>``).
    split_seed:
        Seed of the dataset's train/test split (must match training).
    max_repair_rounds:
        Repair rounds of the pipeline before the full solve.
    extra:
        Free-form values that only enter the blocks' key (a change re-measures them).
    quiet:
        No progress bars and no per-block summary.
    """

    solvers: tuple[str, ...] = SOLVERS
    protocols: tuple[str, ...] = ("closed_loop", "iid")
    n_instances: int = 500
    repeats: int = 3
    warmup: int = 10
    data_dir: Path = Path("datasets")
    split_seed: int = 0
    max_repair_rounds: int = 2
    extra: dict[str, Any] = field(default_factory=dict)
    quiet: bool = False

    def __post_init__(self) -> None:
        from tmpc.datasets.spec import PROTOCOLS

        if self.n_instances <= 0 or self.repeats <= 0 or self.warmup < 0:
            raise ConfigError("n_instances and repeats must be > 0 and warmup >= 0")
        object.__setattr__(self, "solvers", tuple(map(solver_name, self.solvers)))
        unknown = [p for p in self.protocols if p not in PROTOCOLS]
        if unknown or not self.protocols:
            raise ConfigError(
                f"protocols must be among {', '.join(PROTOCOLS)}, got {list(self.protocols)}"
            )

    def key(self) -> str:
        """Hash of everything a stored (robot, solver) block depends on."""
        relevant = {k: v for k, v in to_dict(self).items() if k not in _NOT_IN_KEY}
        relevant["protocol"] = PROTOCOL
        return hashlib.sha256(json.dumps(relevant, sort_keys=True).encode()).hexdigest()[:16]


def load_test_split(
    data_dir: Path, protocol: str, robot: str, split_seed: int, count: int
) -> tuple[Any, np.ndarray]:
    """The dataset ``<data_dir>/<protocol>/<robot>`` and its first ``count`` test instances.

    The test split is by episode, in index order: on closed-loop data whole test
    episodes, step by step. Raises :class:`~tmpc.errors.ConfigError` when the folder
    holds another protocol's data and :class:`~tmpc.errors.DataNotFoundError` when
    the test split is empty.
    """
    from tmpc.datasets.spec import PROTOCOLS
    from tmpc.datasets.store import load_dataset

    dataset = load_dataset(data_dir / protocol / robot)
    if dataset.protocol != protocol:
        raise ConfigError(
            f"{dataset.path} holds {dataset.protocol} data, not {protocol}; regenerate it with "
            f"`tmpc data --robot {robot} --sampler {PROTOCOLS[protocol]}`"
        )
    test = dataset.split(split_seed).test[:count]
    if test.size == 0:
        raise DataNotFoundError(f"the test split of {dataset.path} is empty: generate more data")
    return dataset, test


def block_key(settings_key: str, config: SweepSettings, protocol: str, robot: str) -> str:
    """The key a stored block of (protocol, robot) is valid for: the settings' key and the
    bytes of the files it measures (the models' ``model.json``, the dataset's
    ``dataset.json`` and chunk checksums), so a retrained model re-measures its blocks."""
    digest = hashlib.sha256(settings_key.encode())
    models = config.model_dir / protocol / robot
    data = config.data_dir / protocol / robot
    for path in (models / "transformer" / "model.json", models / "warmstart" / "model.json",
                 data / "dataset.json"):  # fmt: skip
        digest.update(path.read_bytes() if path.exists() else b"-")
    return digest.hexdigest()[:16]


@dataclass
class BlockContext:
    """What one (robot, solver) block needs, built once."""

    robot: Any
    thetas: np.ndarray
    z_star: np.ndarray
    objective: np.ndarray
    instances: np.ndarray
    pipeline: Any
    oracle: Any
    analytic: Any
    fingerprint: str
    sequence: Any = None
    analytic_hot: Any = None


def block_context(
    config: SweepSettings, robot_name: str, solver: str, protocol: str
) -> BlockContext:
    """The test instances of one robot and the controllers every method runs on them."""
    from tmpc.control.loop import PipelineConfig, TransformerMPC
    from tmpc.learn.predictor import OraclePredictor

    dataset, test = load_test_split(
        config.data_dir, protocol, robot_name, config.split_seed, config.n_instances
    )
    model_path = config.model_dir / protocol / robot_name
    pipeline = TransformerMPC.load(
        model_path, solver=solver, max_repair_rounds=config.max_repair_rounds
    )
    qp = pipeline.qp
    oracle_predictor = OraclePredictor(dataset.theta[test], dataset.active[test], dataset.z[test])
    base = PipelineConfig(solver=solver, max_repair_rounds=config.max_repair_rounds)
    oracle = TransformerMPC(qp, oracle_predictor, config=base)
    analytic = TransformerMPC(
        qp, pipeline.predictor, config=PipelineConfig(**{**base.__dict__, "analytic": True})
    )
    persistent = pipeline.adapter.persistent_workspace
    analytic_hot = None
    if persistent:
        hot_config = PipelineConfig(**{**base.__dict__, "analytic": True, "hot_fallback": True})
        analytic_hot = TransformerMPC(qp, pipeline.predictor, config=hot_config)
    return BlockContext(
        pipeline.robot,
        dataset.theta[test],
        dataset.z[test],
        dataset.objective[test],
        dataset.index[test],
        pipeline,
        oracle,
        analytic,
        dataset.fingerprint,
        pipeline.adapter.sequence(pipeline.settings) if persistent else None,
        analytic_hot,
    )
