"""Learned predictors of active constraints (Π^c) and warm starts (Π^w), and baselines.

* :mod:`~tmpc.models.predictor` — the :class:`Predictor` interface of the pipeline;
* :mod:`~tmpc.models.features` — problem structure (tokens, rows), standardisation;
* :mod:`~tmpc.models.transformer` — Π^c / Π^w in PyTorch;
* :mod:`~tmpc.models.baselines` — MLP, random forest, gradient boosting, SVM,
  logistic regression, and the naive predictors;
* :mod:`~tmpc.models.metrics` — exact accuracy, coverage, reduction, ...;
* :mod:`~tmpc.models.trainers` / :mod:`~tmpc.models.train` — training and ``tmpc train``;
* :mod:`~tmpc.models.export` / :mod:`~tmpc.models.deploy` — the fast deployed
  forward and :func:`load_predictor`.

Importing this package does not import PyTorch or scikit-learn.
"""

from tmpc.models.deploy import (
    BaselinePredictor,
    ConstantPredictor,
    TransformerPredictor,
    compiled_available,
    load_pipeline_parts,
    load_predictor,
)
from tmpc.models.predictor import (
    AllInactivePredictor,
    KeepAllPredictor,
    OraclePredictor,
    Predictor,
)

__all__ = [
    "AllInactivePredictor",
    "BaselinePredictor",
    "ConstantPredictor",
    "KeepAllPredictor",
    "OraclePredictor",
    "Predictor",
    "TransformerPredictor",
    "compiled_available",
    "load_pipeline_parts",
    "load_predictor",
]
