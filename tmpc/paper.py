"""The paper's reported numbers, as facts to compare against (never copied into results).

Source: Zinage, Khalil, Bakolas, *TransformerMPC: Accelerating Model Predictive
Control via Transformers*: Fig. 1, 4 and
5 (average computation time over 500 problems, in units of 10⁻² s, of each
solver alone and with TransformerMPC), Fig. 3 (reduction of inactive
constraints) and Fig. 6 (test accuracy of active-constraint prediction, 80/20
split). Their machine: Intel Core i9-10900K @ 3.70 GHz, NVIDIA RTX A4000.
"""

from __future__ import annotations

__all__ = [
    "ACCURACY",
    "MACHINE",
    "REDUCTION",
    "ROBOT_DIMENSIONS",
    "TIMES",
    "paper_speedup",
]

MACHINE = "Intel(R) Core(TM) i9-10900K CPU @ 3.70GHz, NVIDIA RTX A4000"

#: robot → solver → (solver alone, with TransformerMPC), seconds (paper: units of 10⁻² s).
TIMES: dict[str, dict[str, tuple[float, float]]] = {
    robot: {solver: (alone * 1e-2, tmpc * 1e-2) for solver, (alone, tmpc) in table.items()}
    for robot, table in {
        "upkie": {
            "cvxopt": (1.1549, 0.1698),
            "daqp": (0.0303, 0.0174),
            "ecos": (0.4041, 0.26),
            "highs": (0.3020, 0.097),
            "piqp": (0.0654, 0.027),
            "proxqp": (0.0331, 0.0227),
            "qpoases": (1.3923, 0.1698),
        },
        "crazyflie": {
            "cvxopt": (2.8996, 0.4241),
            "daqp": (0.2656, 0.2413),
            "ecos": (0.5882, 0.5111),
            "highs": (2.7345, 0.5208),
            "piqp": (0.8657, 0.3035),
            "proxqp": (0.5085, 0.2484),
            "qpoases": (2.80854, 1.80683),
        },
        "atlas": {
            "cvxopt": (0.95, 0.0272),
            "daqp": (0.045, 0.0178),
            "ecos": (0.632, 0.1609),
            "highs": (0.496, 0.07625),
            "piqp": (0.0992, 0.01518),
            "proxqp": (0.0382, 0.01942),
            "qpoases": (1.221, 0.1389),
        },
    }.items()
}

#: The speedup labels printed on the paper's bars (as printed, rounded by the authors).
SPEEDUP_LABELS: dict[str, dict[str, float]] = {
    "upkie": {"cvxopt": 6.8, "daqp": 1.74, "ecos": 1.55, "highs": 3.11, "piqp": 2.42,
              "proxqp": 1.45, "qpoases": 8.19},
    "crazyflie": {"cvxopt": 6.88, "daqp": 1.2, "ecos": 1.15, "highs": 5.25, "piqp": 2.85,
                  "proxqp": 2.05, "qpoases": 1.55},
    "atlas": {"cvxopt": 34.9, "daqp": 2.52, "ecos": 3.92, "highs": 6.50, "piqp": 6.53,
              "proxqp": 1.96, "qpoases": 8.79},
}  # fmt: skip

#: Percentage of inactive constraints removed (Fig. 3).
REDUCTION: dict[str, float] = {"upkie": 89.0, "crazyflie": 93.6, "atlas": 95.81}

#: Test accuracy (%) of active-constraint prediction (Fig. 6), model → robot → %.
ACCURACY: dict[str, dict[str, float]] = {
    "transformer": {"upkie": 89.0, "crazyflie": 92.0, "atlas": 95.8},
    "mlp": {"upkie": 3.3, "crazyflie": 0.5, "atlas": 12.5},
    "rf": {"upkie": 3.3, "crazyflie": 2.0, "atlas": 4.5},
    "gb": {"upkie": 8.3, "crazyflie": 18.0, "atlas": 12.5},
    "svm": {"upkie": 15.8, "crazyflie": 35.5, "atlas": 41.6},
    "lr": {"upkie": 10.0, "crazyflie": 43.5, "atlas": 42.9},
}

#: (states, inputs) as the paper states them.
ROBOT_DIMENSIONS: dict[str, tuple[int, int]] = {
    "upkie": (15, 7),
    "crazyflie": (12, 4),
    "atlas": (58, 29),
}


def paper_speedup(robot: str, solver: str) -> float:
    """The paper's speedup, recomputed from its two times (alone / with TransformerMPC)."""
    alone, tmpc = TIMES[robot][solver]
    return alone / tmpc
