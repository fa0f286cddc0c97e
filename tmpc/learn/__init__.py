"""Learned predictors of active constraints (Π^c) and warm starts (Π^w), and baselines.

* :mod:`~tmpc.learn.predictor` — the :class:`Predictor` interface of the pipeline;
* :mod:`~tmpc.learn.features` — problem structure (tokens, rows), standardisation;
* :mod:`~tmpc.learn.transformer` — Π^c / Π^w in PyTorch;
* :mod:`~tmpc.learn.baselines` — MLP, random forest, gradient boosting, SVM,
  logistic regression, and the naive predictors;
* :mod:`~tmpc.learn.metrics` — exact accuracy, coverage, reduction, ...;
* :mod:`~tmpc.learn.training.suite` / :mod:`~tmpc.cli.train` — training and ``tmpc train``;
* :mod:`~tmpc.learn.export` / :mod:`~tmpc.learn.deploy` — the fast deployed
  forward and :func:`load_predictor`.

Importing this package does not import PyTorch or scikit-learn.
"""
