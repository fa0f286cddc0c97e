r"""The lean certified MPC step: ``u0, candidate = controller.step(θ)``.

:class:`StepController` answers one MPC step with the exact optimum of the
robot's QP at θ, trying candidate working sets in order and **certifying each
before it is used** (the range-space kernel, :mod:`tmpc.qp.range_space`):

1. ``PREVIOUS`` — the previous step's accepted working set, shifted by one stage
   (:func:`~tmpc.qp.range_space.shift_map`), solved as it is: in closed loop the active
   set rarely changes from one step to the next (skipped after
   :meth:`~StepController.reset` and with ``use_previous=False``);
2. ``PREDICTED`` — the transformer's rows with probability ``>= threshold``, solved as
   they are;
3. ``ACTIVE_SET`` — the dual active-set method (:mod:`tmpc.qp.dual_active_set`) on the
   range-space data, warm-started from the prediction (or the shifted previous set, or
   no row): it always finishes, with the exact optimum or a Farkas ray that proves the
   QP at θ infeasible (:class:`~tmpc.errors.InfeasibleProblemError`, with the evidence);
4. ``FALLBACK`` — only for numerical trouble (an ill-conditioned ``S_WW``, the
   iteration cap): DAQP from a fresh setup warm-started from the best candidate's
   working set (``sense``), never from a stale workspace, its answer made exact by the
   same kernel on DAQP's active rows (or on the vertex candidates of
   :func:`tmpc.qp.polish.vertex_candidates`, as :func:`tmpc.solvers.solve` does).

Candidates 1 to 3 run in **one compiled call** (``tmpc.qp._kernels.RangeSpace.step``),
which also runs the deployed forward of Π^c (``tmpc.learn._forward``) when the
previous set fails: no Python object is created on that path but the returned ``u0``
(a copy) and the call's integer. Batch 1, one thread. Every returned answer holds at
the ``exact`` certificate profile; a step nothing certifies raises
:class:`~tmpc.errors.SolverFailedError`.

**What to apply.** :meth:`~StepController.step` returns the QP's first-stage inputs
``u0 = z*[:nu]``, the leanest answer (what the step benchmark times). For robots
whose QP is in deviation coordinates it is a *deviation*: the Crazyflie's from
hover thrust, Atlas' from ``u_ref - K δx``. The command to apply, in the robot's
units, is :meth:`~tmpc.control.plant_commands.PlantCommands.command`; the
controller itself is what :meth:`tmpc.robots.base.Robot.simulate` takes.

>>> controller = StepController.load("models/closed_loop/crazyflie")  # doctest: +SKIP
>>> motors = controller.command(theta)        # absolute motor commands in [0, 1]
>>> du, candidate = controller.step(theta)    # the QP's Δu_0 (from hover), and a Candidate
>>> result = controller.last_result()          # z, y, active set, certificate, rounds
>>> loop = robot.simulate(x0, controller, 50)  # closed loop; resets the controller first
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.control.daqp_hot import HotDaqp
from tmpc.control.plant_commands import PlantCommands
from tmpc.control.types import WORKING_SET_THRESHOLD
from tmpc.errors import ConfigError, InfeasibleProblemError, SolverFailedError
from tmpc.learn.predictor import Predictor
from tmpc.qp.certificate import Certificate
from tmpc.qp.dual_active_set import farkas_evidence
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.polish import vertex_candidates
from tmpc.qp.range_space import (
    MAX_REPAIR_ROUNDS,
    Candidate,
    Failure,
    RangeSpaceData,
    RangeSpaceKernel,
    StepCode,
)
from tmpc.solvers import solve as solve_qp

__all__ = ["Candidate", "StepController", "StepResult"]

FloatArray = NDArray[np.float64]
_CANDIDATES = tuple(Candidate)
#: The constructor's keywords :meth:`StepController.load` passes on.
_LOAD_OPTIONS = frozenset({"use_previous", "threshold", "max_rounds", "nu", "daqp_settings"})


@dataclass(frozen=True, slots=True)
class StepResult:
    """The full answer of one :meth:`StepController.step` (copies, safe to keep).

    Attributes
    ----------
    u:
        ``(nu,)`` the QP's first-stage inputs ``z[:nu]`` — a deviation for robots whose
        QP is in deviation coordinates (Crazyflie, Atlas); ``command`` is what to apply.
    z:
        ``(n,)`` the exact optimum of the QP at θ.
    y:
        ``(m,)`` its inequality duals (zero outside ``active``).
    active:
        ``(m,)`` the working set it was solved on (the next step shifts it).
    candidate:
        Which candidate answered.
    rounds:
        Repair rounds the kernel used on it.
    certificate:
        Its KKT certificate at the ``exact`` profile (``certificate.exact`` holds).
    """

    u: FloatArray
    z: FloatArray
    y: FloatArray
    active: NDArray[np.bool_]
    candidate: Candidate
    rounds: int
    certificate: Certificate


class StepController(PlantCommands):
    """Certified MPC steps from candidate working sets (see the module docstring).

    Parameters
    ----------
    qp:
        The robot's parametric QP (positive definite P, no equality rows).
    predictor:
        Active-row probabilities from θ (Π^c), or ``None`` for previous set + DAQP only.
    forward:
        The compiled deployed forward of the same Π^c (``tmpc.learn._forward.Forward``),
        run inside the compiled step; without it ``predictor.predict`` runs in Python.
    nu:
        Inputs per stage (``u0`` is ``z[:nu]``); ``robot.nu`` when a robot is given,
        else all of ``z``.
    robot:
        The robot the QP belongs to (for ``nu`` and :meth:`command`; kept as
        :attr:`robot`). Any :class:`~tmpc.robots.base.Robot`, a
        :class:`~tmpc.robots.linear.LinearRobot` included.
    use_previous:
        Try the previous step's shifted set first (``False``: the transformer-only variant).
    threshold:
        Probability from which a row is in the predicted working set.
    max_rounds:
        Repair rounds of the fallback's kernel solves on DAQP's sets (the candidates
        themselves are solved as they are, then the active-set method takes over).
    backend:
        The kernel's backend: ``"auto"``, ``"compiled"`` or ``"numpy"``.
    daqp_settings:
        Overrides of DAQP's settings for the fallback (:class:`~tmpc.control.daqp_hot.HotDaqp`).
    """

    def __init__(
        self,
        qp: ParametricQP,
        predictor: Predictor | None = None,
        *,
        forward: Any = None,
        nu: int | None = None,
        robot: Any = None,
        use_previous: bool = True,
        threshold: float = WORKING_SET_THRESHOLD,
        max_rounds: int = MAX_REPAIR_ROUNDS,
        backend: str = "auto",
        daqp_settings: dict[str, Any] | None = None,
    ) -> None:
        if predictor is not None and (predictor.n_rows, predictor.n_params) != (qp.m, qp.n_params):
            raise ConfigError(
                f"predictor {predictor.name!r} maps θ of size {predictor.n_params} to "
                f"{predictor.n_rows} rows, the QP {qp.name!r} has {qp.n_params} and {qp.m}: "
                "it was trained for another robot or config"
            )
        if not np.isfinite(threshold):
            raise ConfigError(f"threshold must be a finite probability, got {threshold!r}")
        self.qp, self.robot, self.predictor = qp, robot, predictor
        self.use_previous, self.threshold = bool(use_previous), float(threshold)
        self.kernel = RangeSpaceKernel(RangeSpaceData.of(qp), max_rounds, backend)
        self._python_predict: Callable[[ArrayLike], tuple[FloatArray, Any]] | None = None
        #: True when Π^c runs inside the compiled step (no Python on the predicted path).
        self.compiled_forward = False
        if predictor is not None:
            self._attach(predictor, forward)
        nu = (robot.nu if robot is not None else qp.n) if nu is None else nu
        if not 0 < nu <= qp.n:
            raise ConfigError(f"nu must be in 1..{qp.n} (inputs per stage), got {nu}")
        self.nu = int(nu)
        self._u = self.kernel.z[: self.nu]
        self._native_step = self.kernel.native.step
        #: The kernel finishes the step itself (the active-set method) unless Π^c runs in
        #: Python, which then comes first.
        self._complete = self._python_predict is None
        self.daqp_settings = dict(daqp_settings or {})
        self._daqp = HotDaqp(qp, self.daqp_settings)
        self._answered = False
        #: The last answer when no kernel candidate certified it (the general exact path).
        self._exact_answer: StepResult | None = None

    def _attach(self, predictor: Predictor, forward: Any) -> None:
        """Run Π^c inside the compiled step when possible, else ``predictor.predict``."""
        if self.kernel.backend == "numpy":
            self.kernel.set_forward(lambda theta: predictor.predict(theta)[0])
        elif forward is not None and hasattr(forward, "entry"):  # an extension built before
            self.kernel.set_forward(forward)  # `entry` existed runs Π^c from Python instead
            self.compiled_forward = True
        else:
            self._python_predict = predictor.predict

    @classmethod
    def load(
        cls, model_dir: Path | str, *, backend: str = "auto", **options: Any
    ) -> StepController:
        """A controller for the robot and Π^c of a ``tmpc train`` folder.

        ``model_dir`` is a transformer model folder, or the folder holding its
        ``transformer`` sub-folder (as :meth:`tmpc.control.loop.TransformerMPC.load`
        takes). ``backend`` picks both the kernel's and the forward's backend;
        ``options`` are the constructor's keywords (``use_previous``, ``threshold``, ...).
        """
        from tmpc.learn.checkpoint import load_arrays, read_model_json
        from tmpc.learn.deploy import compiled_available, load_pipeline_parts

        unknown = sorted(set(options) - _LOAD_OPTIONS)
        if unknown:
            raise ConfigError(
                f"StepController.load: unknown option(s) {', '.join(unknown)}; use "
                f"{', '.join(sorted(_LOAD_OPTIONS))}"
            )
        folder = Path(model_dir)
        if (
            not (folder / "model.json").exists()
            and (folder / "transformer" / "model.json").exists()
        ):
            folder = folder / "transformer"
        robot, predictor = load_pipeline_parts(folder, warm_start=False, backend=backend)
        forward = None
        if (
            backend != "numpy"
            and compiled_available()
            and read_model_json(folder)["kind"] == "transformer"
        ):
            import tmpc.learn._forward as _forward

            forward = _forward.Forward(load_arrays(folder / "deployed.npz"))
        return cls(robot.qp, predictor, forward=forward, robot=robot, backend=backend, **options)

    # -- the step --------------------------------------------------------------------------

    def step(self, theta: ArrayLike) -> tuple[FloatArray, Candidate]:
        """``(u0, candidate)``: the QP's first-stage inputs ``z*[:nu]`` of the certified
        optimum at θ (a deviation for Crazyflie and Atlas: apply :meth:`command`), and
        which candidate gave it (the full answer: :meth:`last_result`)."""
        try:
            found = self._native_step(theta, self.use_previous, self.threshold, self._complete)
        except (ValueError, TypeError) as error:
            self._answered = False
            raise self.kernel._input_error(theta, None, error) from None
        if self._exact_answer is not None:
            self._exact_answer = None
        if found < 0:
            found = self._slow_path(theta, found)
        self._answered = True
        if self._exact_answer is not None:
            return self._exact_answer.u.copy(), _CANDIDATES[found]
        return self._u.copy(), _CANDIDATES[found]

    def step_result(self, theta: ArrayLike) -> StepResult:
        """:meth:`step`, returning the full :class:`StepResult`."""
        self.step(theta)
        return self.last_result()

    def last_result(self) -> StepResult:
        """The full answer of the last successful :meth:`step` (copies)."""
        if not self._answered:
            raise ConfigError(
                "no step has been answered yet (or the last one failed): call step first"
            )
        if self._exact_answer is not None:
            return self._exact_answer
        kernel = self.kernel
        return StepResult(
            u=self._u.copy(),
            z=kernel.z.copy(),
            y=kernel.y.copy(),
            active=kernel.active.copy(),
            candidate=kernel.candidate,
            rounds=kernel.rounds,
            certificate=kernel.certificate(),
        )

    def reset(self) -> None:
        """Start a new episode: forget the previous working set."""
        self.kernel.reset()
        self._answered = False

    def _solved(self, theta: ArrayLike) -> FloatArray:
        """:meth:`step`, then its ``z*`` (the kernel's buffer, or the exact path's answer)."""
        self.step(theta)
        return self._exact_answer.z if self._exact_answer is not None else self.kernel.z

    def _slow_path(self, theta: ArrayLike, code: int) -> int:
        """After the kernel's step gave no answer (``code``, a :class:`StepCode`): the
        Python predictor's set and the active-set method (when Π^c is not compiled into
        the step), the infeasibility proof, or DAQP from the best candidate: the candidate."""
        try:
            start = self._start_set()
            if self._python_predict is not None and code == StepCode.NUMERICAL:
                probabilities, _ = self._python_predict(theta)
                start = np.asarray(probabilities) >= self.threshold
                found = self.kernel.solve_complete(theta, start, Candidate.PREDICTED)
                if found >= 0:
                    return int(self.kernel.candidate)
                code = StepCode.INFEASIBLE if found == Failure.INFEASIBLE else code
            if code == StepCode.INFEASIBLE:
                self._raise_proven_infeasible(theta)
            return self._fallback(theta, start)
        except InfeasibleProblemError as error:
            self.kernel.reset()  # no certified answer: the next step starts afresh
            self._answered = False
            raise InfeasibleProblemError(
                f"{error} In closed loop, an infeasible step means the state left the region "
                f"where the {self.qp.name} MPC can meet its constraints: check that the loop "
                "applies controller.command(θ), the absolute input, to the plant (step()'s u0 "
                "is the QP's first-stage input, a deviation for some robots)"
            ) from error
        except Exception:
            self.kernel.reset()
            self._answered = False
            raise

    def _raise_proven_infeasible(self, theta: ArrayLike) -> None:
        """Raise :class:`InfeasibleProblemError` when the kernel's Farkas ray proves the QP
        at θ infeasible on the built QP; return (DAQP decides) when it does not."""
        qp = self.qp.instantiate(theta)
        reach = 1e6 * (1.0 + float(np.abs(self.kernel.data.z0).sum()) + float(np.abs(qp.h).max()))
        evidence = farkas_evidence(qp.G, qp.h, self.kernel.ray, reach)
        if evidence is not None:
            raise InfeasibleProblemError(f"{self.qp.name}: the QP at θ is infeasible: {evidence}.")

    def _start_set(self) -> NDArray[np.bool_] | None:
        """The best candidate's working set for DAQP: the prediction made in the kernel,
        else the shifted previous set, else ``None`` (DAQP's own cold start)."""
        kernel = self.kernel
        if self.predictor is not None and self._python_predict is None:
            return kernel.probabilities >= self.threshold
        if self.use_previous and kernel.has_previous:
            return kernel.active[kernel.data.shift]
        return None

    def _fallback(self, theta: ArrayLike, start: NDArray[np.bool_] | None) -> int:
        """DAQP from a fresh setup warm-started from the best candidate's working set (not
        a stale workspace), made exact on its active rows (then, like
        :func:`tmpc.solvers.solve`, on the vertex candidates of its answer)."""
        answer = self._daqp.solve(np.asarray(theta, dtype=float), start)
        qp = None
        if answer is None:  # not optimal: the adapter's cold solve says why, or answers
            qp = self.qp.instantiate(theta)
            solution = solve_qp(qp, "daqp", settings=self.daqp_settings)
            assert solution.x is not None and solution.y is not None
            answer = solution.x, solution.y
        x, y = answer
        if self.kernel.solve(theta, y > 0, Candidate.FALLBACK) >= 0:
            return int(Candidate.FALLBACK)
        qp = qp if qp is not None else self.qp.instantiate(theta)
        for working in vertex_candidates(qp, x, y):
            if self.kernel.solve(theta, working, Candidate.FALLBACK) >= 0:
                return int(Candidate.FALLBACK)
        return self._general_exact(qp)

    def _general_exact(self, qp: Any) -> int:
        """The exact optimum by :func:`tmpc.solvers.solve` (the KKT point of its active set
        by an LU factorisation, not the range-space form) when no candidate set certifies
        in the kernel: e.g. a vertex with ``|W| = n`` rows and an ill-conditioned
        ``S_WW``. The next step starts afresh (no previous set)."""
        solution = solve_qp(qp, "daqp", settings=self.daqp_settings)
        certificate = solution.certificate
        if solution.x is None or solution.y is None or certificate is None or not certificate.exact:
            raise SolverFailedError(
                f"{self.qp.name}: DAQP answered, but no working set of its answer certifies at "
                f"the exact profile ({solution.status}); solve this θ with "
                "tmpc.solvers.solve(qp, 'daqp') to inspect it"
            )
        self.kernel.reset()
        self._exact_answer = StepResult(
            u=solution.x[: self.nu].copy(), z=solution.x.copy(), y=solution.y.copy(),
            active=np.asarray(certificate.active, dtype=bool).copy(),
            candidate=Candidate.FALLBACK, rounds=0, certificate=certificate,
        )  # fmt: skip
        return int(Candidate.FALLBACK)
