"""The compiled hot-path kernels agree with their NumPy reference implementations.

The sample QPs come from the reference data (qpbenchmark's problems, Atlas's
export); they are loaded by fixtures, so a missing reference file skips the
tests that need it, with the reason, instead of failing the collection.
"""

from __future__ import annotations

import numpy as np
import pytest

import tmpc.robots
from tmpc.errors import DataNotFoundError, InvalidProblemError
from tmpc.qp.certificate import _residuals_numpy, certify
from tmpc.qp.kernels import AVAILABLE, compiled
from tmpc.qp.program import QP
from tmpc.qp.qpbenchmark import FAMILIES, load_problem, problem_names
from tmpc.qp.twosided import to_two_sided, to_two_sided_numpy

pytestmark = pytest.mark.skipif(not AVAILABLE, reason="tmpc.qp._kernels is not built")

#: Every fourth of qpbenchmark's problems is sampled.
BENCHMARK_STEP = 4
#: How many QPs each source gives: the sampled problems, two θ per robot.
SOURCES = {
    "qpbenchmark": len(range(0, sum(FAMILIES.values()), BENCHMARK_STEP)),
    "upkie": 2,
    "crazyflie": 2,
    "atlas": 2,
}
#: One case per QP, and one per random row subset of it: ``(source, index, subset)``.
CASES = [
    (source, index, subset)
    for source, count in SOURCES.items()
    for index in range(count)
    for subset in (False, True)
]
IDS = [f"{source}-{index}{'-rows' if subset else ''}" for source, index, subset in CASES]


def _load(source: str) -> list[QP]:
    if source == "qpbenchmark":
        return [load_problem(name) for name in problem_names()[::BENCHMARK_STEP]]
    robot = tmpc.robots.load(source)
    return [robot.qp.instantiate(theta) for theta in robot.sample(SOURCES[source], seed=3)]


@pytest.fixture(scope="module")
def sample_qps() -> dict[str, list[QP] | str]:
    """The QPs of each source, or why its reference data could not be read."""
    loaded: dict[str, list[QP] | str] = {}
    for source in SOURCES:
        try:
            loaded[source] = _load(source)
        except DataNotFoundError as error:
            loaded[source] = f"reference data for {source} is missing: {error}"
    return loaded


@pytest.fixture(params=CASES, ids=IDS)
def case(
    request: pytest.FixtureRequest, sample_qps: dict[str, list[QP] | str]
) -> tuple[QP, np.random.Generator]:
    """One sample QP (or a random row subset of it) and a generator seeded by the case.

    Skips, with the reason, when the QP's reference data is missing.
    """
    source, index, subset = request.param
    qps = sample_qps[source]
    if isinstance(qps, str):
        pytest.skip(qps)
    qp = qps[index]
    if subset:
        rows = np.random.default_rng([list(SOURCES).index(source), index])
        qp = qp.select_rows(rows.random(qp.m) < rows.random())
    return qp, np.random.default_rng(CASES.index(request.param))


def test_every_source_gives_its_sample(sample_qps: dict[str, list[QP] | str]) -> None:
    loaded = {source: qps for source, qps in sample_qps.items() if not isinstance(qps, str)}
    if not loaded:
        pytest.skip("; ".join(str(reason) for reason in sample_qps.values()))
    for source, qps in loaded.items():
        count = SOURCES[source]
        assert len(qps) == count, f"{source} gave {len(qps)} QPs, the cases expect {count}"


def test_kkt_residuals_match_numpy(case: tuple[QP, np.random.Generator]) -> None:
    qp, rng = case
    x, y = rng.normal(size=qp.n), np.abs(rng.normal(size=qp.m))
    y_eq = rng.normal(size=qp.p) if qp.p else None
    kernel = compiled().kkt_residuals(qp.P, qp.q, qp.G, qp.h, x, y, qp.A, qp.b, y_eq)
    reference = _residuals_numpy(qp, x, y, y_eq)
    np.testing.assert_allclose(kernel[0], reference[0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(kernel[1:], reference[1:], rtol=1e-10, atol=1e-9)


def test_two_sided_form_and_row_selection_match_numpy(
    case: tuple[QP, np.random.Generator],
) -> None:
    qp, rng = case
    kernel, reference = to_two_sided(qp), to_two_sided_numpy(qp)
    for name in ("upper", "lower", "C", "constraint", "side", "scale"):
        np.testing.assert_array_equal(getattr(kernel, name), getattr(reference, name))
    assert kernel.n_bounds == reference.n_bounds
    signed = rng.normal(size=kernel.upper.size)
    np.testing.assert_array_equal(kernel.row_duals(signed), reference.row_duals(signed))
    active = rng.random(qp.m) < 0.3
    np.testing.assert_array_equal(kernel.working_set(active), reference.working_set(active))
    rows = np.sort(rng.choice(qp.m, size=qp.m // 2, replace=False))
    fast, slow = qp.rows.select(rows), qp.rows.select_numpy(rows)
    for name in ("stage", "side", "pair", "bound_column", "bound_coefficient"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    assert tuple(fast.quantity) == tuple(slow.quantity)


def test_certify_rejects_non_finite_candidates() -> None:
    qp = QP(np.eye(3), np.zeros(3), np.vstack([np.eye(3), -np.eye(3)]), np.ones(6))
    x = np.zeros(qp.n)
    x[0] = np.nan
    with pytest.raises(InvalidProblemError, match="NaN"):
        certify(qp, x, np.zeros(qp.m))
