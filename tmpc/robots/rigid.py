r"""Quaternion rigid-body helpers: products, rotations, Rodrigues parameters, RK4.

Quaternions are scalar first, :math:`q = (q_w, q_v)`, unit norm, rotating
body-frame vectors into the world frame. Every function is written with
products and square roots only, so that it also accepts complex arrays: the
Jacobians of the Crazyflie model are taken by complex-step differentiation
(exact to machine precision, no step-size trade-off).

* :func:`left_matrix` — :math:`L(q)` with :math:`q \otimes p = L(q) p`.
* :func:`rotation_matrix` — :math:`R(q)`, body to world.
* :func:`attitude_jacobian` — :math:`G(q) = L(q) H`, ``H = [0; I3]``: the
  quaternion's differential w.r.t. a 3-vector of attitude error
  (Jackson et al., *Planning with attitude*, 2021; used by TinyMPC).
* :func:`rodrigues_from_quaternion` / :func:`quaternion_from_rodrigues` —
  :math:`φ = q_v / q_w` and back.
* :func:`rk4` — one Runge-Kutta-4 step with the input held constant (zero-order hold).
* :func:`complex_step_jacobian` — ``∂f/∂x`` by complex steps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "attitude_jacobian",
    "complex_step_jacobian",
    "hat",
    "left_matrix",
    "quaternion_from_axis_angle",
    "quaternion_from_rodrigues",
    "rk4",
    "rodrigues_from_quaternion",
    "rotation_matrix",
]

Array = NDArray[Any]


def hat(w: Array) -> Array:
    """The skew matrix ``[w]×`` with ``[w]× v = w × v``."""
    zero = 0.0 * w[0]
    return np.array([[zero, -w[2], w[1]], [w[2], zero, -w[0]], [-w[1], w[0], zero]])


def left_matrix(q: Array) -> Array:
    r""":math:`L(q)` (4×4) such that :math:`q \otimes p = L(q) p`."""
    w, v = q[0], q[1:]
    top = np.concatenate([[w], -v])
    bottom = np.hstack([v[:, None], w * np.eye(3) + hat(v)])
    return np.vstack([top[None, :], bottom])


def rotation_matrix(q: Array) -> Array:
    """Rotation matrix (body → world) of the unit quaternion ``q``."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def attitude_jacobian(q: Array) -> Array:
    """``G(q) = L(q) H`` (4×3): how ``q`` moves for a small body-frame attitude change."""
    return left_matrix(q)[:, 1:]


def rodrigues_from_quaternion(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues parameters ``φ = q_v / q_w`` (the sign of ``q`` is chosen with ``q_w > 0``)."""
    q = np.asarray(q, dtype=float)
    if q[0] < 0:
        q = -q
    return q[1:] / q[0]


def quaternion_from_rodrigues(phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternion ``(1, φ) / sqrt(1 + |φ|²)``."""
    phi = np.asarray(phi, dtype=float)
    return np.concatenate([[1.0], phi]) / np.sqrt(1.0 + phi @ phi)


def quaternion_from_axis_angle(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    """Unit quaternion of a rotation by ``angle`` (rad) about ``axis``."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def rk4(
    f: Callable[[Array, Array], Array], x: Array, u: Array, dt: float, substeps: int = 1
) -> Array:
    """``substeps`` Runge-Kutta-4 steps of ``ẋ = f(x, u)`` over ``dt``, ``u`` held constant."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * h * k1, u)
        k3 = f(x + 0.5 * h * k2, u)
        k4 = f(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def complex_step_jacobian(
    f: Callable[[NDArray[np.complex128]], NDArray[np.complex128]], x: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``∂f/∂x`` at real ``x`` by complex steps: ``Im f(x + i h e_j) / h`` with ``h = 1e-30``.

    Exact to rounding for ``f`` analytic and real on real inputs (no ``abs``,
    no conjugation, no comparisons on the perturbed values).
    """
    step = 1e-30
    x = np.asarray(x, dtype=float)
    columns = []
    for j in range(x.size):
        probe = x.astype(np.complex128)
        probe[j] += 1j * step
        columns.append(np.imag(f(probe)) / step)
    return np.array(columns).T
