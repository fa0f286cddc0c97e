r"""Rigid-body dynamics of a URDF tree re-rooted at a welded link (Atlas on its left foot).

ReLU-QP's Atlas model (``atlas/PROVENANCE.md``) welds the left foot to the
ground and removes the floating base, so the kinematic tree is rooted at
``l_foot`` and the joints between the foot and the pelvis are traversed
against their URDF direction. This module builds that tree from the URDF and
evaluates its dynamics with Featherstone's algorithms (*Rigid Body Dynamics
Algorithms*, 2008), in spatial (Plücker) coordinates, motion vectors
``(ω, v)``:

* **tree**: breadth-first from the root, children in URDF order; a joint met
  from its URDF child is *flipped*: its axis is negated and its origin
  inverted, so that the joint angle keeps its URDF meaning (``q`` of a flipped
  joint is the same physical posture), as RigidBodyDynamics.jl does. Links
  behind fixed joints are merged into their body (inertias added).
* **each body** ``i``: frame at its joint, :math:`{}^iX_{λ(i)} = X_J(q_i) X_T`,
  motion subspace :math:`S_i = (a_i, 0)`, spatial inertia :math:`I_i`;
* **inverse dynamics** (RNEA) for :math:`c(q, v) = C(q, v) v + g(q)`, with the
  root accelerating upward at :math:`g` to model gravity;
* **mass matrix** (CRBA) :math:`M(q)`; forward dynamics
  :math:`\dot v = M^{-1}(τ - c)`;
* **RK4** with the torque held, and the linearisation of that step by complex
  steps (all arithmetic is complex-safe).

For Atlas the torques of the reference ``u_ref`` balance gravity at ``x_ref``
and the linearisation reproduces the LQR gain of ReLU-QP's export
(``tests/test_robots.py``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import DataNotFoundError
from tmpc.robots.rigid import complex_step_jacobian, hat, rk4

__all__ = ["AtlasModel", "Body"]

FloatArray = NDArray[np.float64]
Array = NDArray[Any]
GRAVITY = 9.81


def _rpy_matrix(rpy: Sequence[float]) -> FloatArray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _pose(element: ET.Element | None) -> FloatArray:
    """4×4 homogeneous transform of a URDF ``<origin>`` (identity when absent)."""
    T = np.eye(4)
    if element is not None:
        T[:3, :3] = _rpy_matrix([float(v) for v in element.get("rpy", "0 0 0").split()])
        T[:3, 3] = [float(v) for v in element.get("xyz", "0 0 0").split()]
    return T


def _attribute(element: ET.Element | None, key: str) -> str:
    value = None if element is None else element.get(key)
    if value is None:
        raise DataNotFoundError(f"malformed URDF: an element lacks its {key!r} attribute")
    return value


def _inverse(T: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def plucker(T: FloatArray) -> FloatArray:
    """Motion transform from parent to child coordinates for ``T`` = child pose in parent."""
    E = T[:3, :3].T
    X = np.zeros((6, 6))
    X[:3, :3] = E
    X[3:, 3:] = E
    X[3:, :3] = -E @ hat(T[:3, 3])
    return X


def spatial_inertia(mass: float, com: FloatArray, inertia_at_com: FloatArray) -> FloatArray:
    """6×6 spatial inertia about the frame origin (``com`` and inertia in that frame)."""
    C = hat(com)
    I_sp = np.zeros((6, 6))
    I_sp[:3, :3] = inertia_at_com + mass * C @ C.T
    I_sp[:3, 3:] = mass * C
    I_sp[3:, :3] = mass * C.T
    I_sp[3:, 3:] = mass * np.eye(3)
    return I_sp


def _link_inertia(link: ET.Element, T_body_link: FloatArray) -> FloatArray:
    inertial = link.find("inertial")
    if inertial is None:
        return np.zeros((6, 6))
    T = T_body_link @ _pose(inertial.find("origin"))
    mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
    assert mass_el is not None and inertia_el is not None
    mass = float(mass_el.get("value", "0"))
    i = {k: float(inertia_el.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    local = np.array(
        [
            [i["ixx"], i["ixy"], i["ixz"]],
            [i["ixy"], i["iyy"], i["iyz"]],
            [i["ixz"], i["iyz"], i["izz"]],
        ]
    )
    R = T[:3, :3]
    return spatial_inertia(mass, T[:3, 3], R @ local @ R.T)


@dataclass(frozen=True)
class Body:
    """One moving body of the re-rooted tree.

    Attributes
    ----------
    joint:
        Name of the revolute joint that moves it.
    parent:
        Index of the parent body, ``-1`` for the welded root.
    X_tree:
        Fixed motion transform from the parent body frame to this joint's frame.
    axis:
        Unit rotation axis in this body's frame.
    inertia:
        Spatial inertia of the body (with the links fixed to it) in its frame.
    """

    joint: str
    parent: int
    X_tree: FloatArray
    axis: FloatArray
    inertia: FloatArray


def build_tree(urdf: Path, root: str, order: Sequence[str] | None = None) -> list[Body]:
    """The bodies of ``urdf`` re-rooted at link ``root``.

    Indexed like ``order`` (joint names) when given, else in the breadth-first
    order of the traversal (children in URDF order).
    """
    try:
        robot = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as error:
        raise DataNotFoundError(f"cannot read the URDF {urdf}: {error}") from error
    links = {_attribute(link, "name"): link for link in robot.findall("link")}
    edges: dict[str, list[tuple[ET.Element, str, bool]]] = {name: [] for name in links}
    for joint in robot.findall("joint"):
        parent = _attribute(joint.find("parent"), "link")
        child = _attribute(joint.find("child"), "link")
        edges[parent].append((joint, child, False))
        edges[child].append((joint, parent, True))
    # frame of each visited link in its body's frame, and the body index it belongs to
    T_body_link: dict[str, FloatArray] = {root: np.eye(4)}
    owner: dict[str, int] = {root: -1}
    raw: list[dict[str, Any]] = []
    queue, seen = [root], {root}
    while queue:
        link = queue.pop(0)
        for joint, other, flipped in edges[link]:
            if other in seen:
                continue
            seen.add(other)
            queue.append(other)
            origin = _pose(joint.find("origin"))
            axis_element = joint.find("axis")
            axis_text = "1 0 0" if axis_element is None else axis_element.get("xyz", "1 0 0")
            axis = np.array([float(v) for v in axis_text.split()])
            pre, post = (np.eye(4), _inverse(origin)) if flipped else (origin, np.eye(4))
            T_parent_pre = T_body_link[link] @ pre
            if joint.get("type") == "fixed":
                T_body_link[other] = T_parent_pre @ post
                owner[other] = owner[link]
                continue
            raw.append(
                {
                    "joint": joint.get("name"),
                    "parent": owner[link],
                    "X_tree": plucker(T_parent_pre),
                    "axis": -axis if flipped else axis,
                    "links": [other],
                }
            )
            owner[other] = len(raw) - 1
            T_body_link[other] = post
    for name, index in owner.items():
        if index >= 0 and name not in raw[index]["links"]:
            raw[index]["links"].append(name)
    position = {body["joint"]: i for i, body in enumerate(raw)}
    order = [body["joint"] for body in raw] if order is None else list(order)
    if sorted(position) != sorted(order):
        raise DataNotFoundError(
            f"{urdf} has the joints {sorted(position)}, expected {sorted(order)}: "
            "not the Atlas URDF"
        )
    bodies = []
    for name in order:
        body = raw[position[name]]
        inertia = sum(_link_inertia(links[ln], T_body_link[ln]) for ln in body["links"])
        parent_index = -1 if body["parent"] < 0 else order.index(raw[body["parent"]]["joint"])
        axis = body["axis"] / np.linalg.norm(body["axis"])
        bodies.append(Body(name, parent_index, body["X_tree"], axis, np.asarray(inertia)))
    if any(b.parent >= i for i, b in enumerate(bodies)):
        raise DataNotFoundError(f"joint order {order} does not list parents before children")
    return bodies


def _rotation_transform(axis: FloatArray, angle: Array) -> Array:
    """Plücker transform of a rotation by ``angle`` about ``axis`` (child from parent)."""
    K = hat(axis)
    E = (np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)).T
    X = np.zeros((6, 6), dtype=E.dtype)
    X[:3, :3] = E
    X[3:, 3:] = E
    return X


def _cross_motion(v: Array) -> Array:
    """``v×`` for motion vectors (6×6)."""
    w0, w1, w2, l0, l1, l2 = v
    zero = 0.0 * w0
    w = [[zero, -w2, w1], [w2, zero, -w0], [-w1, w0, zero]]
    lin = [[zero, -l2, l1], [l2, zero, -l0], [-l1, l0, zero]]
    X = np.zeros((6, 6), dtype=np.result_type(v, float))
    X[:3, :3] = w
    X[3:, 3:] = w
    X[3:, :3] = lin
    return X


class AtlasModel:
    """Forward dynamics, RK4 step and linearisation of a re-rooted joint tree."""

    def __init__(self, bodies: list[Body]) -> None:
        self.bodies = bodies
        self.n = len(bodies)
        self.subspace = [np.concatenate([b.axis, np.zeros(3)]) for b in bodies]

    @classmethod
    def from_urdf(cls, urdf: Path, order: Sequence[str], root: str = "l_foot") -> AtlasModel:
        """The model of ``urdf`` welded at link ``root``, joints in ``order``."""
        return cls(build_tree(urdf, root, order))

    def _transforms(self, q: Array) -> list[Array]:
        return [_rotation_transform(b.axis, q[i]) @ b.X_tree for i, b in enumerate(self.bodies)]

    def bias(self, q: Array, v: Array, X: list[Array] | None = None) -> Array:
        """``c(q, v) = C(q, v) v + g(q)``: the torques that give zero acceleration (RNEA)."""
        X = self._transforms(q) if X is None else X
        gravity = np.array([0.0, 0.0, 0.0, 0.0, 0.0, GRAVITY])  # root accelerates upward
        vel: list[Array] = []
        acc: list[Array] = []
        f: list[Array] = []
        for i, body in enumerate(self.bodies):
            Sv = self.subspace[i] * v[i]
            v_parent = np.zeros(6) if body.parent < 0 else vel[body.parent]
            a_parent = gravity if body.parent < 0 else acc[body.parent]
            vi = X[i] @ v_parent + Sv
            ai = X[i] @ a_parent + _cross_motion(vi) @ Sv
            vel.append(vi)
            acc.append(ai)
            f.append(body.inertia @ ai - _cross_motion(vi).T @ (body.inertia @ vi))
        tau: list[Array] = [np.zeros(())] * self.n
        for i in range(self.n - 1, -1, -1):
            tau[i] = self.subspace[i] @ f[i]
            parent = self.bodies[i].parent
            if parent >= 0:
                f[parent] = f[parent] + X[i].T @ f[i]
        return np.array(tau)

    def mass_matrix(self, q: Array, X: list[Array] | None = None) -> Array:
        """``M(q)`` by the composite-rigid-body algorithm."""
        X = self._transforms(q) if X is None else X
        composite = [b.inertia.astype(np.result_type(q, float)) for b in self.bodies]
        M = np.zeros((self.n, self.n), dtype=np.result_type(q, float))
        for i in range(self.n - 1, -1, -1):
            parent = self.bodies[i].parent
            if parent >= 0:
                composite[parent] = composite[parent] + X[i].T @ composite[i] @ X[i]
            F = composite[i] @ self.subspace[i]
            M[i, i] = self.subspace[i] @ F
            j = i
            while self.bodies[j].parent >= 0:
                F = X[j].T @ F
                j = self.bodies[j].parent
                M[i, j] = M[j, i] = F @ self.subspace[j]
        return M

    def derivative(self, x: Array, tau: Array) -> Array:
        """``ẋ = (v, M⁻¹(τ - c))`` for ``x = (q, v)``."""
        q, v = x[: self.n], x[self.n :]
        X = self._transforms(q)
        accel = np.linalg.solve(self.mass_matrix(q, X), tau - self.bias(q, v, X))
        return np.concatenate([v, accel])

    def step(self, x: Array, tau: Array, dt: float, substeps: int = 1) -> FloatArray:
        """The state ``dt`` seconds later, RK4 with ``tau`` held."""
        return np.asarray(rk4(self.derivative, x, tau, dt, substeps), dtype=float)

    def linearise(self, x: FloatArray, tau: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
        """``(A_d, B_d)``: Jacobians of one RK4 step at ``(x, tau)`` (complex steps)."""
        x, tau = np.asarray(x, dtype=float), np.asarray(tau, dtype=float)
        Ad = complex_step_jacobian(lambda s: rk4(self.derivative, s, tau + 0j, dt), x)
        Bd = complex_step_jacobian(lambda u: rk4(self.derivative, x + 0j, u, dt), tau)
        return Ad, Bd
