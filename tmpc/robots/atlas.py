r"""Atlas balancing on its left foot: ReLU-QP's condensed torque-limited MPC.

**Problem** (ReLU-QP, Bishop et al. 2024; facts in ``atlas/PROVENANCE.md``).
Atlas v5 as a fixed-base chain rooted at the left foot (foot welded to the
ground, floating base removed), 29 revolute joints, all torque-actuated;
:math:`x = (q, v) \in \mathbb R^{58}`, :math:`u \in \mathbb R^{29}`.
The dynamics are linearised at the balanced posture :math:`(x_{ref}, u_{ref})`
(RK4, :math:`h = 0.01` s) → :math:`A_d, B_d`; :math:`K` and the terminal cost
are the infinite-horizon LQR gain and cost-to-go. Horizon 2, decision
:math:`z = (δu_0, δu_1)` with the LQR-pre-stabilised inputs
:math:`u_k = -K δx_k + δu_k`. Per instance only :math:`δx = x - x_{ref}`
changes:

.. math::

    \min_z \tfrac12 z^\top H z + (g + g_{x0} δx)^\top z
    \quad\text{s.t.}\quad l + L δx \le A z \le u + L δx,

with :math:`A = [[I, 0], [-K B_d, I]]` and :math:`L = [K; K(A_d - B_d K)]`:
the torque limits :math:`|u_{ref} + u_k| \le τ_{max}` of both stages. tmpc reads
these arrays from ``atlas_dynamics.npz`` (the export of ReLU-QP's example) and
writes each two-sided row as two one-sided rows, upper side first:
row ``2i`` is ``A_i z <= u_i + L_i δx``, row ``2i+1`` is
``-A_i z <= -l_i - L_i δx``. Row ``i`` of the export is stage ``i // 29``,
joint ``i % 29`` in the chain order of :data:`JOINTS`. θ = δx (58 values).

Because :math:`K` is the LQR gain and the terminal cost its cost-to-go,
:math:`g_{x0} ≈ 0` and the unconstrained optimum is :math:`z = 0`: rows become
active only when the LQR torque saturates. The sampler therefore draws
perturbations large enough to saturate some joints (config fields).

**Simulation.** The export holds :math:`K`, :math:`K B_d` and
:math:`K(A_d - B_d K)` but not :math:`A_d, B_d` themselves (29 × 58 products
of 58 × 58 and 58 × 29 unknowns: underdetermined), so no dynamics can be
derived from it. :mod:`tmpc.robots.atlas_dynamics` implements the
foot-rooted rigid-body model of the URDF (recursive Newton-Euler and
composite rigid bodies, RK4) for :meth:`Atlas.step`; its linearisation is
checked against the export's :math:`K` in the tests (gravity torques equal
``u_ref`` to 1e-13, the LQR gain of its :math:`(A_d, B_d)` equals the
export's to 1e-11 relative). A library such as pinocchio (``pip install pin``)
would root the URDF's tree at the pelvis; the foot-rooted tree, with the
joints between foot and pelvis flipped, is what this module builds, with no
dependency beyond NumPy.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.config import DATA_DIR_ENV, data_dir
from tmpc.errors import ConfigError, DataNotFoundError, InvalidParameterError
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.rows import RowMetadata
from tmpc.robots.base import ParameterLayout, Robot, Signal, sampler_rng

if TYPE_CHECKING:
    from tmpc.robots.atlas_dynamics import AtlasModel

__all__ = ["JOINTS", "Atlas", "AtlasConfig", "AtlasExport", "load_export"]

FloatArray = NDArray[np.float64]

#: The 29 joints in the export's state order: breadth-first from the left foot
#: (ReLU-QP's ``joints(mech)`` order; tau_max of PROVENANCE.md follows it).
JOINTS: tuple[str, ...] = (
    "l_leg_akx", "l_leg_aky", "l_leg_kny", "l_leg_hpy", "l_leg_hpx", "l_leg_hpz",
    "back_bkz", "r_leg_hpz", "back_bky", "r_leg_hpx", "back_bkx", "r_leg_hpy",
    "l_arm_shz", "r_arm_shz", "r_leg_kny", "l_arm_shx", "r_arm_shx", "r_leg_aky",
    "l_arm_ely", "r_arm_ely", "r_leg_akx", "l_arm_elx", "r_arm_elx", "l_arm_uwy",
    "r_arm_uwy", "l_arm_mwx", "r_arm_mwx", "l_arm_lwy", "r_arm_lwy",
)  # fmt: skip
N_JOINTS = len(JOINTS)
EXPORT_FILE = "atlas_dynamics.npz"
REFERENCE_FILE = "atlas_ref.npz"
URDF_FILE = "atlas_all.urdf"
#: Sampling period of the export's RK4 linearisation (s).
SAMPLING_PERIOD = 0.01
HORIZON = 2


#: Token groupings of θ (:attr:`AtlasConfig.tokens`).
TOKEN_GROUPINGS = ("limb", "joint")


def _limb(joint: str) -> str:
    """``back``, ``l_leg``, ``r_leg``, ``l_arm`` or ``r_arm``: the limb of a joint."""
    return "back" if joint.startswith("back") else "_".join(joint.split("_")[:2])


def atlas_tokens(grouping: str) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """The tokens of θ = (δq, δv): per limb or per joint, each its joints' ``(δq_j, δv_j)``."""
    if grouping == "joint":
        return tuple((j, (i, N_JOINTS + i)) for i, j in enumerate(JOINTS))
    limbs: dict[str, list[int]] = {}
    for i, joint in enumerate(JOINTS):
        limbs.setdefault(_limb(joint), []).extend((i, N_JOINTS + i))
    return tuple((limb, tuple(sorted(indices))) for limb, indices in limbs.items())


@dataclass(frozen=True)
class AtlasConfig:
    """Configuration of the Atlas balancing QP.

    Attributes
    ----------
    data_dir:
        Folder holding ``atlas_dynamics.npz``, ``atlas_ref.npz`` and
        ``atlas_all.urdf``; ``None`` means ``tmpc.config.data_dir() / "atlas"``.
    position_range:
        Sampled joint-angle perturbation ``δq_j`` uniform in ``[-a, a]`` (rad).
    velocity_range:
        Sampled joint-velocity perturbation ``δv_j`` uniform in ``[-a, a]`` (rad/s).
    simulation_substeps:
        RK4 sub-steps per 0.01 s step of the nonlinear simulator.
    clamp_torques:
        When true, :meth:`Atlas.step` clips torques to ``±τ_max`` as ReLU-QP's
        simulation does; it refuses, either way, torques beyond the limits by more
        than :data:`~tmpc.robots.base.INPUT_LIMIT_TOLERANCE` (relative).
    tokens:
        How θ is cut into transformer tokens: ``"limb"`` (default), 5 tokens — the
        back and each leg and arm, each token the ``(δq_j, δv_j)`` of its joints —
        or ``"joint"``, one token per joint (29). Measured on the closed-loop data
        (same training budget): the same exact accuracy (96.3 %) at a batch-1
        forward of about 10 µs instead of 42 µs (the cost grows with the tokens).
    """

    data_dir: Path | None = None
    position_range: float = 0.05
    velocity_range: float = 0.5
    simulation_substeps: int = 1
    clamp_torques: bool = True
    tokens: str = "limb"

    def __post_init__(self) -> None:
        for name in ("position_range", "velocity_range"):
            if getattr(self, name) < 0:
                raise ConfigError(f"AtlasConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.simulation_substeps < 1:
            raise ConfigError(
                f"AtlasConfig.simulation_substeps must be >= 1, got {self.simulation_substeps}"
            )
        if self.tokens not in TOKEN_GROUPINGS:
            raise ConfigError(
                f"AtlasConfig.tokens must be one of {', '.join(TOKEN_GROUPINGS)}, "
                f"got {self.tokens!r}"
            )

    @property
    def folder(self) -> Path:
        """The resolved data folder."""
        return Path(self.data_dir) if self.data_dir is not None else data_dir() / "atlas"


@dataclass(frozen=True, eq=False)
class AtlasExport:
    """The arrays of ``atlas_dynamics.npz`` and ``atlas_ref.npz`` (see the module docstring)."""

    H: FloatArray
    g: FloatArray
    A: FloatArray
    l: FloatArray  # noqa: E741
    u: FloatArray
    g_x0: FloatArray
    lu_x0: FloatArray
    x_ref: FloatArray
    u_ref: FloatArray

    @property
    def torque_limits(self) -> FloatArray:
        """``τ_max`` (29,) in N m, recovered as ``(u - l) / 2`` of the first stage."""
        return 0.5 * (self.u[:N_JOINTS] - self.l[:N_JOINTS])

    @property
    def gain(self) -> FloatArray:
        """The LQR gain ``K`` (29 × 58): the first block of ``lu_x0``."""
        return self.lu_x0[:N_JOINTS]


def _missing(folder: Path, what: str) -> DataNotFoundError:
    return DataNotFoundError(
        f"Atlas data {what} not found in {folder}. Put ReLU-QP's export there "
        f"({EXPORT_FILE}, {REFERENCE_FILE}, {URDF_FILE}; see atlas/PROVENANCE.md), pass "
        f"data_dir=... to tmpc.robots.load('atlas'), or point ${DATA_DIR_ENV} at the folder "
        "above it"
    )


def load_export(folder: Path) -> AtlasExport:
    """Read and check the export in ``folder``, or :class:`DataNotFoundError`."""
    if not folder.is_dir():
        raise _missing(folder, "directory")
    arrays: dict[str, FloatArray] = {}
    for file, keys in (
        (EXPORT_FILE, ("H", "g", "A", "l", "u", "g_x0", "lu_x0")),
        (REFERENCE_FILE, ("x_ref", "u_ref")),
    ):
        path = folder / file
        if not path.exists():
            raise _missing(folder, file)
        with np.load(path, allow_pickle=False) as archive:
            missing = [k for k in keys if k not in archive]
            if missing:
                raise DataNotFoundError(
                    f"{path} lacks the arrays {', '.join(missing)}; re-export it"
                )
            arrays.update({k: np.asarray(archive[k], dtype=float) for k in keys})
    n = 2 * N_JOINTS
    shapes = {"H": (n, n), "g": (n,), "A": (n, n), "l": (n,), "u": (n,), "g_x0": (n, n),
              "lu_x0": (n, n), "x_ref": (n,), "u_ref": (N_JOINTS,)}  # fmt: skip
    for key, shape in shapes.items():
        if arrays[key].shape != shape:
            raise DataNotFoundError(
                f"{folder}: {key} has shape {arrays[key].shape}, expected {shape}; "
                "this is not ReLU-QP's Atlas export"
            )
    return AtlasExport(**arrays)


def export_qp(export: AtlasExport) -> ParametricQP:
    """The one-sided parametric QP of the export (rows interleaved upper, lower)."""
    n = export.H.shape[0]
    G = np.empty((2 * n, n))
    G[0::2], G[1::2] = export.A, -export.A
    h0 = np.empty(2 * n)
    h0[0::2], h0[1::2] = export.u, -export.l
    h_theta = np.empty((2 * n, n))
    h_theta[0::2], h_theta[1::2] = export.lu_x0, -export.lu_x0
    rows = np.arange(2 * n)
    constraint = rows // 2
    metadata = RowMetadata(
        stage=constraint // N_JOINTS,
        quantity=tuple(f"tau[{JOINTS[i % N_JOINTS]}]" for i in constraint),
        side=np.where(rows % 2 == 0, 1, -1),
        pair=rows ^ 1,
    )
    return ParametricQP(
        P=0.5 * (export.H + export.H.T),
        G=G,
        q0=export.g,
        q_theta=export.g_x0,
        h0=h0,
        h_theta=h_theta,
        rows=metadata,
        name="atlas",
    )


class Atlas(Robot):
    """Atlas one-foot balancing (module docstring): 58 states, 29 inputs, θ = δx.

    Layout tokens (:attr:`AtlasConfig.tokens`): by default one per limb (back,
    legs, arms), each the ``(δq_j, δv_j)`` of its joints — a joint's angle and
    velocity act together on its own torque rows (the LQR term ``K δx``), and
    attention across limbs mirrors the chain's coupling; or one per joint.
    """

    name = "atlas"
    nx = 2 * N_JOINTS
    nu = N_JOINTS
    horizon = HORIZON

    def __init__(self, config: AtlasConfig | None = None) -> None:
        self.config = config or AtlasConfig()
        self.export = load_export(self.config.folder)
        self.qp = export_qp(self.export)
        names = tuple(f"dq[{j}]" for j in JOINTS) + tuple(f"dv[{j}]" for j in JOINTS)
        self.layout = ParameterLayout(
            names=names,
            groups={
                "initial_state": slice(0, 2 * N_JOINTS),
                "position": slice(0, N_JOINTS),
                "velocity": slice(N_JOINTS, 2 * N_JOINTS),
            },
            tokens=atlas_tokens(self.config.tokens),
        )

    @property
    def sampling_period(self) -> float:
        """Seconds between MPC steps (the export's RK4 step, 0.01 s)."""
        return SAMPLING_PERIOD

    @property
    def equilibrium(self) -> FloatArray:
        """The balanced posture ``x_ref`` (at rest; ``u_ref`` holds it)."""
        return self.export.x_ref.copy()

    @property
    def torque_limits(self) -> FloatArray:
        """``τ_max`` per joint (N m)."""
        return self.export.torque_limits

    @cached_property
    def model(self) -> AtlasModel:
        """The foot-rooted rigid-body model of the URDF (built on first use)."""
        from tmpc.robots.atlas_dynamics import AtlasModel

        urdf = self.config.folder / URDF_FILE
        if not urdf.exists():
            raise _missing(self.config.folder, URDF_FILE)
        return AtlasModel.from_urdf(urdf, JOINTS)

    @cached_property
    def linearisation(self) -> tuple[FloatArray, FloatArray]:
        """``(A_d, B_d)`` of the rigid-body model at the export's reference (RK4, 0.01 s)."""
        return self.model.linearise(self.export.x_ref, self.export.u_ref, SAMPLING_PERIOD)

    @property
    def A(self) -> FloatArray:
        """Discrete ``A_d`` (58 × 58) of the rigid-body model (computed on first use)."""
        return self.linearisation[0]

    @property
    def B(self) -> FloatArray:
        """Discrete ``B_d`` (58 × 29) of the rigid-body model (computed on first use)."""
        return self.linearisation[1]

    def theta(self, state: ArrayLike, reference: ArrayLike | None = None) -> FloatArray:
        """θ = ``state - x_ref`` (Atlas has no reference beyond the balanced posture)."""
        x = np.asarray(state, dtype=float)
        if x.shape != (self.nx,):
            raise InvalidParameterError(f"atlas state has shape {x.shape}, expected ({self.nx},)")
        if reference is not None:
            raise InvalidParameterError("atlas takes no reference: θ is the state error only")
        return x - self.export.x_ref

    def state_signals(self) -> tuple[Signal, ...]:
        """Joint angles ``q[j]`` (rad) then joint velocities ``v[j]`` (rad/s), unbounded."""
        return tuple(Signal(f"q[{j}]", "rad") for j in JOINTS) + tuple(
            Signal(f"v[{j}]", "rad/s") for j in JOINTS
        )

    def input_signals(self) -> tuple[Signal, ...]:
        """Joint torques ``tau[j]`` (N m) within ``±τ_max``."""
        return tuple(
            Signal(f"tau[{j}]", "N m", -float(t), float(t))
            for j, t in zip(JOINTS, self.torque_limits, strict=True)
        )

    def first_input(self, z: ArrayLike, theta: ArrayLike) -> FloatArray:
        """Joint torques ``u_ref - K δx + δu_0`` (N m)."""
        z = np.asarray(z, dtype=float)
        dx = np.asarray(theta, dtype=float)
        return self.export.u_ref - self.export.gain @ dx + z[:N_JOINTS]

    def step(self, state: ArrayLike, u: ArrayLike) -> FloatArray:
        """The rigid-body model 0.01 s later (RK4) under the absolute torques ``u`` (N m).

        Torques beyond ``±τ_max`` by more than the input tolerance are refused
        (:meth:`~tmpc.robots.base.Robot.check_input`); with ``clamp_torques`` the
        rounding within it is clipped, as ReLU-QP's simulation clamps.
        """
        x = np.asarray(state, dtype=float)
        if x.shape != (self.nx,):
            raise InvalidParameterError(f"atlas step needs a (58,) state, got {x.shape}")
        clipped = self.check_input(u)
        tau = clipped if self.config.clamp_torques else np.asarray(u, dtype=float)
        return self.model.step(x, tau, SAMPLING_PERIOD, self.config.simulation_substeps)

    def _perturbations(self, n: int, rng: np.random.Generator) -> FloatArray:
        cfg = self.config
        dq = rng.uniform(-1.0, 1.0, (n, N_JOINTS)) * cfg.position_range
        dv = rng.uniform(-1.0, 1.0, (n, N_JOINTS)) * cfg.velocity_range
        return np.hstack([dq, dv])

    def initial_states(self, n: int, seed: int) -> FloatArray:
        """``(n, 58)`` states ``x_ref + δx`` with δx from the config's uniform ranges."""
        return self.export.x_ref + self._perturbations(n, sampler_rng(n, seed))

    def sample(self, n: int, seed: int) -> FloatArray:
        """``(n, 58)`` θ = δx, uniform per joint in the config's ranges."""
        return self._perturbations(n, sampler_rng(n, seed))
