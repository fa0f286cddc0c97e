"""The accuracy rows of both protocols: subset accuracies and the previous-shifted baseline."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from tmpc.learn.features import ProblemSpec
from tmpc.learn.training.evaluation import protocol_metrics, shift_map, shifted

#: Two stages × (u upper, u lower) and one row of no stage.
SPEC = ProblemSpec(
    robot="toy",
    n_params=1,
    n_decision=2,
    tokens=(("x", (0,)),),
    row_stage=np.array([0, 0, 1, 1, -1]),
    row_quantity=("u[0]", "u[0]", "u[0]", "u[0]", "x[0]"),
    row_side=np.array([1, -1, 1, -1, 0]),
)


def test_the_shift_moves_each_stage_one_step_earlier() -> None:
    source = shift_map(SPEC)
    np.testing.assert_array_equal(source, [2, 3, 2, 3, 4])  # last stage and stageless keep theirs
    previous = np.array([[False, False, True, False, True]])
    np.testing.assert_array_equal(shifted(previous, source), [[True, False, True, False, True]])


def test_subset_accuracies_count_only_their_instances() -> None:
    true = np.array([[0, 0], [1, 0], [0, 1], [0, 1]], dtype=bool)
    predicted = np.array([[0, 0], [1, 0], [0, 0], [0, 1]], dtype=bool)
    train_sets = {np.packbits(np.array([[1, 0]], dtype=bool), axis=1)[0].tobytes()}
    metrics = protocol_metrics(true, predicted, train_sets)
    assert metrics["exact_accuracy"] == 0.75
    assert metrics["share_nonempty"] == 0.75 and metrics["exact_accuracy_nonempty"] == 2 / 3
    # unseen in training: the empty set and {1}
    assert metrics["share_unseen"] == 0.75 and metrics["exact_accuracy_unseen"] == 2 / 3


def test_a_subset_that_does_not_occur_has_no_accuracy() -> None:
    true = np.zeros((3, 2), dtype=bool)
    metrics = protocol_metrics(true, true, set())
    assert np.isnan(metrics["exact_accuracy_nonempty"]) and metrics["share_nonempty"] == 0.0


@pytest.fixture(scope="module")
def closed_loop_rows(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, str]]:
    from tmpc.cli.main import main
    from tmpc.datasets.generate import generate
    from tmpc.datasets.spec import GenerationConfig

    root = tmp_path_factory.mktemp("protocols")
    config = GenerationConfig(
        n=400, chunk_size=100, sampler="closed_loop", episode_steps=20, fallback_solvers=()
    )
    generate("upkie", root / "data", config, quiet=True)
    words = ["train", "--robot", "upkie", "--data", str(root / "data"), "--out",
             str(root / "models"), "--results", str(root), "--model", "all_inactive,most_frequent",
             "--quiet"]  # fmt: skip
    assert main(words) == 0
    with (root / "accuracy.csv").open() as handle:
        return list(csv.DictReader(handle))


def test_closed_loop_rows_carry_the_protocol_and_the_previous_shifted_baseline(
    closed_loop_rows: list[dict[str, str]],
) -> None:
    models = {(r["model"], r["threshold_kind"]) for r in closed_loop_rows}
    names = ("all_inactive", "most_frequent", "previous_shifted")
    assert models == {(m, k) for m in names for k in ("0.5", "coverage")}
    assert {r["protocol"] for r in closed_loop_rows} == {"closed_loop"}
    by_model = {r["model"]: r for r in closed_loop_rows if r["threshold_kind"] == "0.5"}
    empty = by_model["all_inactive"]
    # always-empty is exact on exactly the empty instances and on no non-empty one
    assert float(empty["exact_accuracy"]) == pytest.approx(1 - float(empty["share_nonempty"]))
    assert float(empty["exact_accuracy_nonempty"]) == 0.0
    shifted_row = by_model["previous_shifted"]
    assert 0.0 <= float(shifted_row["exact_accuracy"]) <= 1.0
    assert float(shifted_row["instances"]) == float(empty["instances"]) == 80  # 4 of 20 episodes


def test_an_accuracy_csv_without_protocol_reads_as_iid(tmp_path: Path) -> None:
    from tmpc.learn.metrics import write_accuracy_csv

    path = tmp_path / "accuracy.csv"
    path.write_text("robot,model,threshold_kind,exact_accuracy\nupkie,lr,0.5,0.5\n")
    write_accuracy_csv([{"protocol": "closed_loop", "robot": "upkie", "model": "lr",
                         "threshold_kind": "0.5", "exact_accuracy": 0.9}], path)  # fmt: skip
    with path.open() as handle:
        rows = {(r["protocol"], r["exact_accuracy"]) for r in csv.DictReader(handle)}
    assert rows == {("iid", "0.5"), ("closed_loop", "0.9")}
