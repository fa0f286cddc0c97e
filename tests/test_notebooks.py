"""Every notebook in ``notebooks/`` executes (nbclient), and is committed without outputs.

The notebooks generate their own small data or read the committed results
(``TMPC_RESULTS`` / ``TMPC_DATA`` / ``TMPC_MODELS``, defaulting to the
repository's folders) and degrade gracefully when those are absent, so they
also run on a clean clone. Each has its own time limit.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tmpc.config import REPO_ROOT

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((REPO_ROOT / "notebooks").glob("*.ipynb"))
#: Seconds one notebook may run (they take 2–20 s each on the 2-core development machine).
TIMEOUT = 300
#: Notebooks that take more than 10 s (they train models).
SLOW = {"03_models"}


def _ids(path: Path) -> str:
    return path.stem


def test_there_is_a_notebook_per_section() -> None:
    prefixes = {path.name[:2] for path in NOTEBOOKS}
    assert {"01", "02", "03", "04", "05", "06", "07"} <= prefixes


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_committed_without_outputs(path: Path) -> None:
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    assert notebook.cells[0].cell_type == "markdown", "a notebook starts with its prose"
    for cell in notebook.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, (
                f"{path.name}: clear the outputs before committing "
                "(jupyter nbconvert --clear-output --inplace)"
            )


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW else p for p in NOTEBOOKS],
    ids=_ids,
)
def test_notebook_executes(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        notebook,
        timeout=TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()
    errors = [
        output
        for cell in notebook.cells
        if cell.cell_type == "code"
        for output in cell.outputs
        if output.output_type == "error"
    ]
    assert not errors
