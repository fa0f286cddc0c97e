"""What ``tmpc train`` is configured with: :class:`ModelsConfig` and the per-robot defaults.

Every model of one robot's dataset is trained from one :class:`ModelsConfig`
(``--config`` YAML). :data:`ROBOT_DEFAULTS` records the per-robot changes to its
defaults and how they were chosen; :data:`MODELS` lists every model by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from tmpc.config import to_dict
from tmpc.errors import ConfigError
from tmpc.learn.baselines import BASELINES, NAIVE, BaselineConfig
from tmpc.learn.training.fitting import TrainConfig
from tmpc.learn.transformer import TransformerConfig

__all__ = ["MODELS", "ROBOT_DEFAULTS", "ModelsConfig", "default_config", "merge_fields"]


#: Every model ``tmpc train --model`` knows, in report order.
MODELS = ("transformer", "warmstart", *BASELINES, *NAIVE)


def _warm_start() -> TransformerConfig:
    return TransformerConfig(dropout=0.0, linear_skip=True)


@dataclass(frozen=True)
class ModelsConfig:
    """Everything ``tmpc train`` can be configured with (``--config`` YAML).

    Attributes
    ----------
    classifier:
        Architecture of Π^c.
    classifier_training:
        Training of Π^c.
    warm_start:
        Architecture of Π^w.
    warm_start_training:
        Training of Π^w (its ``loss`` and ``positive_weight`` are unused: MSE).
    baselines:
        Budget of the scikit-learn baselines.
    target_coverage:
        Fraction of validation instances the coverage threshold must cover.
    split_seed:
        Seed of the 80/20 split (the same for every model and benchmark).
    """

    classifier: TransformerConfig = field(default_factory=TransformerConfig)
    classifier_training: TrainConfig = field(default_factory=TrainConfig)
    warm_start: TransformerConfig = field(default_factory=_warm_start)
    warm_start_training: TrainConfig = field(default_factory=TrainConfig)
    baselines: BaselineConfig = field(default_factory=BaselineConfig)
    target_coverage: float = 0.995
    split_seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.target_coverage <= 1.0:
            raise ConfigError(f"target_coverage must be in (0, 1], got {self.target_coverage}")


_SMALL = {"d_model": 16, "n_heads": 2, "d_feedforward": 32}


#: Per-robot changes to :class:`ModelsConfig`'s defaults (fields as in the YAML file),
#: chosen on the *validation* split of the default datasets (``tmpc data``, 20 000
#: instances, seed 0); test-split exact accuracy at threshold 0.5 quoted for reference:
#:
#: * Crazyflie (m = 320, 5 tokens): the defaults, d = 32 with dropout 0.1 (41.1 %;
#:   without dropout 38.6 %, d = 64 33.8 %, with the linear skip 33.8 %).
#: * Upkie (m = 100, 5 scalar tokens): d = 16 without dropout (90.9 % after 486
#:   epochs; d = 32 89.3 %), 3× cheaper at inference.
#: * Atlas (m = 116, 29 joint tokens): d = 16, linear skip pre-fitted by logistic
#:   regression, coupling layer, learning rate 5e-4 (93.8 %; d = 32 without the
#:   skip 84.4 %, logistic regression alone 92.8 %): most of its active set is
#:   linear in θ, and the bigger encoder over-fits within a few epochs.
ROBOT_DEFAULTS: dict[str, dict[str, Any]] = {
    "upkie": {"classifier": {**_SMALL, "dropout": 0.0}, "warm_start": _SMALL},
    "atlas": {
        "classifier": {**_SMALL, "dropout": 0.0, "linear_skip": True, "coupling": True},
        "classifier_training": {"learning_rate": 5e-4},
        "warm_start": _SMALL,
    },
}


def merge_fields(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``update``, nested mappings merged key by key."""
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge_fields(merged[key], value)
        else:
            merged[key] = value
    return merged


def default_config(robot: str | None = None) -> ModelsConfig:
    """:class:`ModelsConfig` with the changes of :data:`ROBOT_DEFAULTS` for ``robot``."""
    from tmpc.config import from_dict

    values = merge_fields(to_dict(ModelsConfig()), ROBOT_DEFAULTS.get(robot or "", {}))
    return from_dict(ModelsConfig, values)
