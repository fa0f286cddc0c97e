"""The discrete-time LQR: the terminal cost and gain of a linear MPC."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_discrete_are

__all__ = ["lqr"]

FloatArray = NDArray[np.float64]


def lqr(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Infinite-horizon discrete LQR: cost-to-go ``P`` and gain ``K`` (``u = -K x``).

    ``P`` solves the discrete algebraic Riccati equation
    ``P = Q + Aᵀ P A - Aᵀ P B (R + Bᵀ P B)⁻¹ Bᵀ P A`` and
    ``K = (R + Bᵀ P B)⁻¹ Bᵀ P A`` (``scipy.linalg.solve_discrete_are``).
    """
    A, B, Q, R = (np.asarray(M, dtype=float) for M in (A, B, Q, R))
    P = np.asarray(solve_discrete_are(A, B, Q, R), dtype=np.float64)
    P = 0.5 * (P + P.T)
    K = np.asarray(np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), dtype=np.float64)
    return P, K
