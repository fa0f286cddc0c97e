"""tmpc.qp.program, tmpc.qp.certificate, tmpc.qp.twosided and tmpc.config on tiny known cases."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from tmpc.config import (
    apply_overrides,
    data_dir,
    from_dict,
    load_yaml,
    parse_override,
    reference_file,
    to_dict,
)
from tmpc.errors import (
    ConfigError,
    DataNotFoundError,
    InvalidParameterError,
    InvalidProblemError,
    NonConvexError,
)
from tmpc.qp.certificate import PROFILES, Tolerances, certify
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.program import QP
from tmpc.qp.rows import RowMetadata, find_row_pairs
from tmpc.qp.twosided import to_two_sided
from tmpc.solvers.support import signed_multipliers

# --- QP validation -----------------------------------------------------------------------


def test_wrong_shapes_are_rejected() -> None:
    with pytest.raises(InvalidProblemError, match=r"q has shape \(3,\), expected \(2,\)"):
        QP(np.eye(2), np.zeros(3), np.eye(2), np.ones(2))
    with pytest.raises(InvalidProblemError, match="square"):
        QP(np.ones((2, 3)), np.zeros(2), np.zeros((0, 2)), np.zeros(0))
    with pytest.raises(InvalidProblemError, match=r"h has shape \(3,\)"):
        QP(np.eye(2), np.zeros(2), np.eye(2), np.ones(3))
    with pytest.raises(InvalidProblemError, match="A and b must be given together"):
        QP(np.eye(2), np.zeros(2), np.eye(2), np.ones(2), A=np.ones((1, 2)))
    with pytest.raises(InvalidProblemError, match="not a numeric array"):
        QP(np.eye(2), ["a", "b"], np.eye(2), np.ones(2))


def test_nan_and_inf_are_rejected() -> None:
    with pytest.raises(InvalidProblemError, match="1 NaN or infinite"):
        QP(np.eye(2), np.array([0.0, np.nan]), np.eye(2), np.ones(2))
    with pytest.raises(InvalidProblemError, match="remove rows without a finite limit"):
        QP(np.eye(2), np.zeros(2), np.eye(2), np.array([1.0, np.inf]))


def test_non_symmetric_and_indefinite_p() -> None:
    with pytest.raises(NonConvexError, match="not symmetric"):
        QP(np.array([[1.0, 1.0], [0.0, 1.0]]), np.zeros(2), np.eye(2), np.ones(2))
    with pytest.raises(NonConvexError, match="indefinite"):
        QP(np.diag([1.0, -1.0]), np.zeros(2), np.eye(2), np.ones(2))
    QP(np.diag([1.0, 0.0]), np.zeros(2), np.eye(2), np.ones(2))  # semidefinite is fine


def test_qp_copies_and_selects_rows(named_qps) -> None:
    data = np.eye(2)
    qp = QP(data, np.zeros(2), np.eye(2), np.ones(2))
    data[0, 0] = 5.0
    assert qp.P[0, 0] == 1.0
    box = named_qps["box"].qp
    reduced = box.select_rows(np.array([0, 4]))
    assert reduced.m == 2 and reduced.rows.quantity == ("row[0]", "row[4]")
    np.testing.assert_array_equal(reduced.G, box.G[[0, 4]])
    with pytest.raises(InvalidProblemError, match="row indices"):
        box.select_rows(np.array([7]))
    assert box.objective(named_qps["box"].x) == pytest.approx(0.5 * 2.25 - 2 - 3 - 0.25)


def test_parametric_qp_instantiates_and_checks_theta() -> None:
    P, G = np.eye(2), np.vstack([np.eye(2), -np.eye(2)])
    family = ParametricQP(P, G, np.zeros(2), np.eye(2), np.ones(4), np.zeros((4, 2)), name="toy")
    qp = family.instantiate(np.array([1.0, 2.0]))
    np.testing.assert_array_equal(qp.q, [1.0, 2.0])
    batch = family.instantiate_batch(np.array([[1.0, 2.0], [3.0, 4.0]]))
    np.testing.assert_array_equal(batch[1].q, [3.0, 4.0])
    with pytest.raises(InvalidParameterError, match=r"toy expects \(2,\)"):
        family.instantiate(np.zeros(3))
    with pytest.raises(InvalidParameterError, match="NaN or infinite"):
        family.instantiate(np.array([np.nan, 0.0]))
    with pytest.raises(InvalidParameterError, match="instantiate_batch"):
        family.instantiate(np.zeros((2, 2)))
    composed = family.compose(np.array([[1.0], [1.0]]), np.array([0.0, 1.0]))
    np.testing.assert_array_equal(composed.instantiate(np.array([2.0])).q, [2.0, 3.0])


# --- rows -------------------------------------------------------------------------------------


def test_find_row_pairs() -> None:
    G = np.array([[1.0, 2.0], [0.0, 1.0], [-1.0, -2.0], [3.0, 0.0], [-2.0, -4.0]])
    pair = find_row_pairs(G)
    # row 0 pairs with its exact negation 2 only, not with the scaled row 4
    assert pair.tolist() == [2, -1, 0, -1, -1]
    assert find_row_pairs(np.zeros((0, 3))).tolist() == []


def test_row_metadata_select_keeps_pairs() -> None:
    G = np.vstack([np.eye(2), -np.eye(2)])
    rows = RowMetadata.generic(G, stage=[0, 1, 0, 1])
    assert rows.pair.tolist() == [2, 3, 0, 1] and rows.side.tolist() == [1, 1, -1, -1]
    kept = rows.select(np.array([3, 1, 0]))
    assert kept.pair.tolist() == [1, 0, -1]  # 3 <-> 1 survive, 0 lost its partner 2
    assert kept.side.tolist() == [-1, 1, 0]
    assert kept.stage.tolist() == [1, 1, 0]
    assert kept.label(0) == "row[3] lower @k=1"
    with pytest.raises(InvalidProblemError, match=r"RowMetadata.stage has shape"):
        RowMetadata(np.zeros(2), ("a",), np.zeros(1), np.zeros(1))


# --- certificates -------------------------------------------------------------------------------


def test_certificate_of_the_optimum(named_qp) -> None:
    cert = certify(named_qp.qp, named_qp.x, named_qp.y, "high", y_eq=named_qp.y_eq)
    assert cert.optimal, cert.failures()
    assert cert.objective == pytest.approx(named_qp.qp.objective(named_qp.x))


def test_perturbed_solution_fails(named_qps) -> None:
    box = named_qps["box"]
    moved = box.x + np.array([1e-3, 0.0, 0.0])
    failures = certify(box.qp, moved, box.y).failures()
    assert any(f.startswith("primal") for f in failures)
    assert any(f.startswith("dual residual") for f in failures)
    inner = box.x - np.array([1e-3, 0.0, 0.0])  # feasible, but not stationary
    assert not certify(box.qp, inner, box.y).optimal


def test_flipped_dual_fails(named_qps) -> None:
    box = named_qps["box"]
    flipped = box.y.copy()
    flipped[0] = -flipped[0]
    failures = certify(box.qp, box.x, flipped).failures()
    assert any(f.startswith("dual_sign") for f in failures)
    missing = certify(box.qp, box.x, None)  # no duals: stationarity fails
    assert not missing.optimal


def test_complementarity_and_gap() -> None:
    qp = QP(np.eye(1), np.zeros(1), np.eye(1), np.ones(1))  # optimum x = 0, row slack 1
    cert = certify(qp, np.zeros(1), np.array([0.5]))  # dual on an inactive row
    assert cert.complementarity == pytest.approx(0.5)
    assert cert.duality_gap == pytest.approx(0.5)
    assert not cert.optimal


def test_active_and_strongly_active_masks(named_qps) -> None:
    item = named_qps["degenerate"]
    cert = certify(item.qp, item.x, item.y)
    assert cert.active.tolist() == [True, True, False]
    assert cert.strongly_active.tolist() == [True, False, False]
    assert cert.weakly_active.tolist() == [False, True, False]


def test_tolerances_are_checked() -> None:
    with pytest.raises(InvalidProblemError, match=r"Tolerances\.primal"):
        Tolerances(primal=-1.0)
    assert PROFILES["high"].primal < PROFILES["default"].primal < PROFILES["low"].primal
    qp = QP(np.eye(1), np.zeros(1), np.eye(1), np.ones(1))
    with pytest.raises(InvalidProblemError, match=r"x has shape"):
        certify(qp, np.zeros(2))
    with pytest.raises(InvalidProblemError, match="not a solution"):
        certify(qp, np.array([np.nan]))


# --- two-sided form -----------------------------------------------------------------------------


def test_two_sided_bounds_and_rows(named_qps) -> None:
    box = to_two_sided(named_qps["box"].qp)
    assert box.n_bounds == 3 and box.n_general == 0
    np.testing.assert_array_equal(box.lb, -np.ones(3))
    np.testing.assert_array_equal(box.ub, np.ones(3))
    rows = to_two_sided(named_qps["two_sided_rows"].qp)
    assert rows.n_bounds == 0 and rows.n_general == 2
    np.testing.assert_array_equal(rows.l, [-1.0, -2.0])
    np.testing.assert_array_equal(rows.u, [1.0, 2.0])
    assert rows.constraint.tolist() == [0, 1, 0, 1] and rows.side.tolist() == [1, 1, -1, -1]


def test_two_sided_scaling_and_duplicates() -> None:
    # 2 x0 <= 4 is the bound x0 <= 2 (scale 2); a second x0 <= 3 stays a general row
    G = np.array([[2.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    form = to_two_sided(QP(np.eye(2), np.zeros(2), G, np.array([4.0, 3.0, 5.0])))
    assert form.ub[0] == 2.0 and form.scale[0] == 2.0
    assert form.n_general == 2 and form.constraint.tolist() == [0, 2, 3]


def test_two_sided_duals_round_trip(named_qps) -> None:
    for name in ("box", "two_sided_rows", "degenerate"):
        item = named_qps[name]
        form = to_two_sided(item.qp)
        signed = signed_multipliers(form, item.y)
        np.testing.assert_allclose(form.row_duals(signed), item.y)
    box = to_two_sided(named_qps["box"].qp)
    assert box.working_set(named_qps["box"].active).tolist() == [1, -1, 0]


# --- config -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Inner:
    rate: float = 1.0


@dataclass(frozen=True)
class _Config:
    horizon: int = 10
    name: str = "upkie"
    weights: tuple[float, ...] = (1.0, 2.0)
    inner: _Inner = field(default_factory=_Inner)
    path: Path | None = None


def test_config_from_dict_and_overrides() -> None:
    config = from_dict(_Config, {"horizon": 20, "weights": [3, 4], "inner": {"rate": 2}})
    assert config.horizon == 20 and config.weights == (3.0, 4.0) and config.inner.rate == 2.0
    changed = apply_overrides(config, {"name": "atlas", "path": "/tmp/x"})
    assert changed.name == "atlas" and changed.path == Path("/tmp/x")
    assert to_dict(changed)["path"] == "/tmp/x"
    assert parse_override("horizon=30") == ("horizon", 30)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"horizont": 20}, "unknown field"),
        ({"horizon": 2.5}, "must be an integer"),
        ({"horizon": True}, "must be an integer"),
        ({"name": 3}, "must be a string"),
        ({"weights": 1.0}, "must be a list"),
        ({"inner": 3}, "must be a mapping"),
        ({"inner": {"rat": 1}}, "unknown field"),
    ],
)
def test_config_errors(values, message) -> None:
    with pytest.raises(ConfigError, match=message):
        from_dict(_Config, values)


def test_override_errors(tmp_path) -> None:
    with pytest.raises(ConfigError, match="unknown override"):
        apply_overrides(_Config(), {"horizn": 3})
    with pytest.raises(ConfigError, match="key=value"):
        parse_override("horizon")
    bad = tmp_path / "bad.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping at top level"):
        load_yaml(bad)
    with pytest.raises(DataNotFoundError):
        load_yaml(tmp_path / "missing.yaml")


def test_reference_data_location(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TMPC_DATA_DIR", str(tmp_path))
    assert data_dir() == tmp_path
    with pytest.raises(DataNotFoundError, match="TMPC_DATA_DIR"):
        reference_file("nothing", "here.npz")
    (tmp_path / "here.npz").write_bytes(b"")
    assert reference_file("here.npz") == tmp_path / "here.npz"
