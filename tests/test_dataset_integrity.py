"""Integrity of dataset files: checksummed chunks, verified reads, a resume that repairs.

Every test damages a copy of one tiny toy dataset (``tests/toy_robot.py``: 60
instances in chunks of 25, the last one partial) the way a user's disk, an
interrupted copy or a stray edit would, and checks that every reader
(:func:`load_dataset`, :func:`load_arrays`, the card) raises a
:class:`TmpcError` naming the file and the fix, and that rerunning
:func:`generate` with the same arguments regenerates exactly what was lost.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tmpc.datasets.card import build_card
from tmpc.datasets.chunkfile import CHECKSUM_SCHEME, array_checksum, read_chunk
from tmpc.datasets.generate import check_out_folder, generate, prepare_folder
from tmpc.datasets.spec import GenerationConfig, RobotSpec
from tmpc.datasets.store import chunk_path, load_arrays, load_dataset, read_chunk_logs
from tmpc.errors import ConfigError, CorruptDataError, DataNotFoundError, TmpcError

TOY = RobotSpec("toy_robot:load")
CONFIG = GenerationConfig(n=60, chunk_size=25, fallback_solvers=())
FIX = "rerun `tmpc data` with the same arguments"


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete toy dataset, never modified."""
    folder = tmp_path_factory.mktemp("reference") / "d"
    generate(TOY, folder, CONFIG, quiet=True)
    return folder


@pytest.fixture
def dataset(reference: Path, tmp_path: Path) -> Path:
    """A copy of the reference dataset, for a test to damage."""
    return Path(shutil.copytree(reference, tmp_path / "d"))


def files(folder: Path) -> dict[str, bytes]:
    """The bytes of every chunk archive, every chunk log's data, and dataset.json."""
    chunks = sorted((folder / "chunks").glob("chunk_*.npz"))
    content = {f.name: f.read_bytes() for f in [*chunks, folder / "dataset.json"]}
    for log in sorted((folder / "chunks").glob("chunk_*.json")):
        data = json.loads(log.read_text())
        content[log.name] = json.dumps([data[k] for k in ("failures", "solvers")]).encode()
    return content


def rewrite(path: Path, change: Callable[[dict[str, np.ndarray]], None], comment: bool) -> None:
    """Rewrite the chunk ``path`` with its arrays changed, keeping its checksum if ``comment``."""
    arrays, _ = read_chunk(path)
    with zipfile.ZipFile(path) as archive:
        old_comment = archive.comment
    change(arrays)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w") as member:
                np.lib.format.write_array(member, value, allow_pickle=False)
        if comment:
            archive.comment = old_comment


def flip_label(arrays: dict[str, np.ndarray]) -> None:
    """One label of one instance changed."""
    arrays["active"][3, 0] = not arrays["active"][3, 0]


def readers(folder: Path) -> list[Callable[[], object]]:
    """Every way tmpc reads a dataset: training and benchmarks, extra arrays, the card."""
    return [
        lambda: load_dataset(folder),
        lambda: load_arrays(folder, ["attempts"]),
        lambda: build_card(folder),
    ]


# --- what is written --------------------------------------------------------------------


def test_every_chunk_carries_the_checksum_of_its_arrays(reference: Path) -> None:
    chunks = sorted((reference / "chunks").glob("chunk_*.npz"))
    assert len(chunks) == 3
    for path in chunks:
        with zipfile.ZipFile(path) as archive:
            comment = archive.comment.decode()
        with np.load(path) as archive:
            arrays = {name: archive[name] for name in archive.files}
        assert comment == f"tmpc-chunk {array_checksum(arrays)}"
        read, verified = read_chunk(path)
        assert verified and read.keys() == arrays.keys()
        for name, value in arrays.items():
            np.testing.assert_array_equal(read[name], value)
    meta = json.loads((reference / "dataset.json").read_text())
    assert meta["chunk_checksum"] == CHECKSUM_SCHEME


def test_checksum_covers_names_dtypes_shapes_and_values() -> None:
    base = {"a": np.arange(6, dtype=np.int64), "b": np.array(["daqp", "piqp"])}
    same = array_checksum(base)
    assert same.startswith(f"{CHECKSUM_SCHEME}:") and len(same) == len(CHECKSUM_SCHEME) + 65
    assert array_checksum(dict(reversed(base.items()))) == same  # independent of order
    variants = [
        {**base, "a": base["a"].reshape(2, 3)},
        {**base, "a": base["a"].astype(np.int32)},
        {**base, "a": base["a"].astype(">i8")},
        {"c": base["a"], "b": base["b"]},
        {**base, "a": np.array([0, 1, 2, 3, 4, 7])},
        {**base, "b": np.array(["daqp", "piqq"])},
        {"a": base["a"]},
    ]
    checksums = {array_checksum(v) for v in variants}
    assert same not in checksums and len(checksums) == len(variants)


def test_fingerprint_is_still_the_hash_of_index_theta_labels_and_z(reference: Path) -> None:
    data = load_dataset(reference)
    digest = hashlib.sha256()
    for array in (data.index, data.theta, data.active, data.z):
        digest.update(np.ascontiguousarray(array).tobytes())
    digest.update(b"toy")
    assert data.fingerprint == digest.hexdigest()[:16]


# --- truncated, altered, foreign chunks -------------------------------------------------


def test_truncated_chunk_is_a_tmpc_error_naming_the_file(dataset: Path) -> None:
    path = chunk_path(dataset, 25)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    for read in readers(dataset):
        with pytest.raises(CorruptDataError, match=re.escape(str(path))) as caught:
            read()
        assert isinstance(caught.value, TmpcError) and not isinstance(caught.value, OSError)
        assert "not a readable chunk archive" in str(caught.value) and FIX in str(caught.value)
        assert caught.value.path == str(path)


def test_truncated_chunk_is_reported_and_regenerated_on_resume(
    dataset: Path, reference: Path
) -> None:
    path = chunk_path(dataset, 25)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.warns(UserWarning, match=rf"{re.escape(str(path))}: not a readable chunk"):
        report = generate(TOY, dataset, CONFIG, quiet=True)
    assert (report.chunks_written, report.chunks_reused) == (1, 2)
    assert len(report.regenerated) == 1 and str(path) in report.regenerated[0]
    assert files(dataset) == files(reference)
    assert load_dataset(dataset).fingerprint == load_dataset(reference).fingerprint


def test_flipped_label_is_a_tmpc_error(dataset: Path) -> None:
    path = chunk_path(dataset, 0)
    rewrite(path, flip_label, comment=True)  # a valid archive, with the old checksum
    for read in readers(dataset):
        with pytest.raises(CorruptDataError, match=re.escape(str(path))) as caught:
            read()
        assert "do not match the checksum" in str(caught.value) and FIX in str(caught.value)


def test_label_rewritten_by_another_program_is_a_tmpc_error(dataset: Path) -> None:
    path = chunk_path(dataset, 50)
    arrays, _ = read_chunk(path)
    flip_label(arrays)
    np.savez_compressed(path, **arrays)  # what a user's script would do: no checksum
    with pytest.raises(CorruptDataError, match=rf"{re.escape(str(path))}.*no checksum"):
        load_dataset(dataset)


def test_altered_chunk_is_regenerated_on_resume(dataset: Path, reference: Path) -> None:
    rewrite(chunk_path(dataset, 0), flip_label, comment=True)
    with pytest.warns(UserWarning, match="do not match the checksum.*regenerating chunk 0"):
        report = generate(TOY, dataset, CONFIG, quiet=True)
    assert report.chunks_written == 1
    assert files(dataset) == files(reference)
    np.testing.assert_array_equal(load_dataset(dataset).active, load_dataset(reference).active)


def test_chunk_of_other_instances_is_refused_and_regenerated(
    dataset: Path, reference: Path
) -> None:
    shutil.copy(chunk_path(dataset, 0), chunk_path(dataset, 25))  # valid, but the wrong one
    with pytest.raises(CorruptDataError, match=r"chunk_000000025\.npz.*instances 0\.\.24"):
        load_dataset(dataset)
    with pytest.warns(UserWarning, match="not only its own 25..49"):
        assert generate(TOY, dataset, CONFIG, quiet=True).chunks_written == 1
    assert files(dataset) == files(reference)


def test_chunk_file_of_another_dataset_is_refused(dataset: Path) -> None:
    stray = chunk_path(dataset, 7)
    shutil.copy(chunk_path(dataset, 0), stray)
    with pytest.raises(CorruptDataError, match=r"does not plan \(chunk_000000007\.npz\)"):
        load_arrays(dataset, ["theta"])


# --- missing chunks and chunk logs ------------------------------------------------------


def test_deleted_chunk_is_a_clear_error_and_regenerated(dataset: Path, reference: Path) -> None:
    chunk_path(dataset, 25).unlink()
    message = r"incomplete: 1 of its 3 chunks are missing \(chunk_000000025\.npz\)"
    with pytest.raises(DataNotFoundError, match=message):
        load_dataset(dataset)
    report = generate(TOY, dataset, CONFIG, quiet=True)
    assert (report.chunks_written, report.regenerated) == (1, ())  # an unfinished run: no alarm
    assert files(dataset) == files(reference)


def test_deleted_chunk_log_is_regenerated_on_resume(dataset: Path, reference: Path) -> None:
    log = chunk_path(dataset, 25, ".json")
    log.unlink()
    with pytest.raises(DataNotFoundError, match=re.escape(str(log))):
        read_chunk_logs(dataset)  # what the card and failures.json are built from
    with pytest.warns(UserWarning, match=r"its log chunk_000000025\.json is missing"):
        report = generate(TOY, dataset, CONFIG, quiet=True)
    assert report.chunks_written == 1 and log.is_file()
    assert files(dataset) == files(reference)
    assert report.card["instances"] == build_card(reference)["instances"]


def test_corrupt_chunk_log_is_a_tmpc_error_and_regenerated(dataset: Path, reference: Path) -> None:
    log = chunk_path(dataset, 50, ".json")
    log.write_text('{"chunk": 2, "first"')
    with pytest.raises(CorruptDataError, match=rf"{re.escape(str(log))} is corrupt: not valid"):
        build_card(dataset)
    with pytest.warns(UserWarning, match=r"chunk_000000050\.npz: .*not valid JSON"):
        assert generate(TOY, dataset, CONFIG, quiet=True).chunks_written == 1
    assert files(dataset) == files(reference)


# --- dataset.json and the output folder -------------------------------------------------


@pytest.mark.parametrize("content", ['{"robot": "toy", "generation"', "[1, 2]", "\xff\xfe"])
def test_corrupt_dataset_json_is_a_tmpc_error(dataset: Path, content: str) -> None:
    meta = dataset / "dataset.json"
    meta.write_bytes(content.encode("latin-1"))
    for read in (*readers(dataset), lambda: generate(TOY, dataset, CONFIG, quiet=True)):
        with pytest.raises(CorruptDataError, match=re.escape(str(meta))) as caught:
            read()
        assert f"delete {dataset} and rerun `tmpc data`" in str(caught.value)


def test_out_under_proc_is_a_config_error(tmp_path: Path) -> None:
    if not Path("/proc").is_dir():
        pytest.skip("no /proc on this system")
    folder = Path("/proc/nope")
    with pytest.raises(ConfigError, match=r"--out /proc/nope.*give an --out"):
        check_out_folder(folder)  # refused here unless root, who may write to /proc...
        prepare_folder(folder, {"robot": "toy"})  # ...but still cannot create a folder in it
    with pytest.raises(ConfigError, match="/proc/nope"):
        generate(TOY, folder / "data", CONFIG, quiet=True)
    assert not folder.exists()


def test_out_under_a_file_is_a_config_error(tmp_path: Path) -> None:
    (tmp_path / "file.txt").write_text("not a folder")
    with pytest.raises(ConfigError, match=r"lies under .*file\.txt, a file"):
        check_out_folder(tmp_path / "file.txt" / "data")


# --- datasets written before chunks had checksums ---------------------------------------


def make_old(folder: Path) -> None:
    """Turn a dataset into one written before checksums: no checksum, none recorded."""
    for path in sorted((folder / "chunks").glob("chunk_*.npz")):
        rewrite(path, lambda arrays: None, comment=False)
    meta = json.loads((folder / "dataset.json").read_text())
    del meta["chunk_checksum"]
    (folder / "dataset.json").write_text(json.dumps(meta))


def test_old_chunks_load_unverified_with_a_warning(dataset: Path, reference: Path) -> None:
    make_old(dataset)
    with pytest.warns(UserWarning, match=r"3 of its 3 chunks .* load unverified.*--out"):
        old = load_dataset(dataset)
    new = load_dataset(reference)
    assert old.fingerprint == new.fingerprint
    np.testing.assert_array_equal(old.z, new.z)
    with pytest.warns(UserWarning, match="unverified"):
        report = generate(TOY, dataset, CONFIG, quiet=True)
    assert (report.chunks_written, report.regenerated) == (0, ())  # kept as they are


def test_old_chunks_are_still_checked_for_damage(dataset: Path) -> None:
    make_old(dataset)
    path = chunk_path(dataset, 25)
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(CorruptDataError, match=re.escape(str(path))):
        load_dataset(dataset)
    chunk_path(dataset, 0).unlink()  # regenerated with a checksum; the others stay old
    with pytest.warns(UserWarning) as caught:
        generate(TOY, dataset, CONFIG, quiet=True)
    messages = [str(w.message) for w in caught]
    assert any("chunk_000000025.npz: not a readable chunk archive" in m for m in messages)
    assert any("1 of its 3 chunks (chunk_000000050.npz)" in m for m in messages)
    assert read_chunk(chunk_path(dataset, 0))[1] and read_chunk(path)[1]
    assert not read_chunk(chunk_path(dataset, 50))[1]
