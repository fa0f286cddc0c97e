"""Learned predictors of active constraints (Π^c) and warm starts (Π^w), and baselines."""

from tmpc.models.predictor import (
    AllInactivePredictor,
    KeepAllPredictor,
    OraclePredictor,
    Predictor,
)

__all__ = ["AllInactivePredictor", "KeepAllPredictor", "OraclePredictor", "Predictor"]
