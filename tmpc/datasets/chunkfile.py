"""The files of one dataset chunk: written atomically with a checksum, read back verified.

A chunk ``chunks/chunk_<first>.npz`` is a zip archive of ``.npy`` members, one
per array (what ``numpy.load`` reads), whose archive comment holds the
checksum of its arrays::

    tmpc-chunk sha256-v1:<64 hex digits>

**Checksum** (:func:`array_checksum`, scheme :data:`CHECKSUM_SCHEME`): SHA-256
over the arrays in name order; each contributes a length-prefixed JSON header
``[name, dtype.str, shape]`` (byte order included) and then its length-prefixed
C-order bytes, so that no two different contents hash alike. It is computed
from the arrays in memory and written inside the same file, so the one atomic
rename of :func:`write_chunk` stores both. :func:`read_chunk` recomputes it
from what it reads: a truncated archive, a damaged member (zip CRC or deflate
error) and an array changed and rewritten all raise
:class:`~tmpc.errors.CorruptDataError`, naming the file and the fix.

**Chunks without a checksum** (written before checksums existed) read as
*unverified*; the caller decides (:mod:`tmpc.datasets.store` warns, or refuses
when the dataset's ``dataset.json`` records ``chunk_checksum``: then a missing
checksum means the file was rewritten by another program).

**Chunk log** ``chunks/chunk_<first>.json`` (failures, solve times, seconds):
:func:`read_chunk_log` checks it has the keys and list lengths tmpc writes.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import CorruptDataError, DataNotFoundError

__all__ = [
    "CHECKSUM_SCHEME",
    "CHUNK_DIR",
    "LOG_KEYS",
    "array_checksum",
    "chunk_path",
    "read_chunk",
    "read_chunk_log",
    "regenerate_hint",
    "write_chunk",
    "write_json",
]

CHUNK_DIR = "chunks"
#: Name of the checksum definition, stored with every checksum (and in ``dataset.json``).
CHECKSUM_SCHEME = "sha256-v1"
_COMMENT_PREFIX = "tmpc-chunk "
#: Fixed time stamp of the zip members, so that equal arrays give equal files.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
#: What a damaged archive or ``.npy`` member raises while it is read (a damaged
#: ``.npy`` header fails to parse; a damaged zip offset fails to seek: OSError).
_READ_ERRORS = (
    zipfile.BadZipFile,
    zlib.error,
    EOFError,
    ValueError,
    NotImplementedError,
    SyntaxError,
    tokenize.TokenError,
    struct.error,
    OSError,
)
#: Keys of every chunk log.
LOG_KEYS = ("chunk", "first", "count", "stored", "failures", "solve_time", "solvers", "seconds")


def chunk_path(folder: Path | str, first: int, suffix: str = ".npz") -> Path:
    """``folder/chunks/chunk_<first:09d><suffix>``: the file of the chunk starting at ``first``."""
    return Path(folder) / CHUNK_DIR / f"chunk_{first:09d}{suffix}"


def regenerate_hint(path: Path | str) -> str:
    """How to get a good copy of the chunk file ``path`` (or its log) back."""
    path = Path(path)
    out = f" (--out {path.parent.parent})" if path.parent.name == CHUNK_DIR else ""
    return f"delete it and rerun `tmpc data` with the same arguments{out} to regenerate it"


def _replace_atomically(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` through a hidden temporary file in the same folder, then rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(temporary, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def array_checksum(arrays: Mapping[str, NDArray[Any]]) -> str:
    """``"sha256-v1:<hex>"``: the checksum of ``arrays`` (see the module docstring).

    Independent of the mapping's order; sensitive to every name, dtype, shape and byte.
    """
    digest = hashlib.sha256()
    for name in sorted(arrays):
        value = np.asarray(arrays[name])
        header = json.dumps([name, value.dtype.str, list(value.shape)]).encode()
        data = value.tobytes(order="C")
        for part in (header, data):
            digest.update(len(part).to_bytes(8, "little"))
            digest.update(part)
    return f"{CHECKSUM_SCHEME}:{digest.hexdigest()}"


def write_chunk(path: Path | str, arrays: Mapping[str, NDArray[Any]]) -> None:
    """Write ``arrays`` as a compressed ``.npz``, with their checksum, atomically.

    Same arrays → same bytes (the zip members carry a fixed time stamp, unlike
    ``numpy.savez``), and a reader never sees a half-written file: the data go
    to a temporary file that is renamed over ``path`` once complete. The
    archive comment holds :func:`array_checksum` of the arrays.
    """
    values = {name: np.asarray(value) for name, value in arrays.items()}
    comment = (_COMMENT_PREFIX + array_checksum(values)).encode()

    def write(handle: IO[bytes]) -> None:
        with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, value in values.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                with archive.open(info, "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, value, allow_pickle=False)
            archive.comment = comment

    _replace_atomically(Path(path), write)


def write_json(path: Path | str, content: Any) -> None:
    """Write ``content`` as indented JSON (sorted keys) atomically."""
    text = json.dumps(content, indent=2, sort_keys=True, default=str) + "\n"
    _replace_atomically(Path(path), lambda handle: handle.write(text.encode()))


def _corrupt(path: Path, reason: str) -> CorruptDataError:
    message = f"{path} is corrupt: {reason}; {regenerate_hint(path)}"
    return CorruptDataError(message, path=str(path), reason=reason)


def _stored_checksum(path: Path, comment: bytes) -> str | None:
    """The checksum in an archive comment; None when there is none (an old chunk)."""
    if not comment:
        return None
    text = comment.decode("utf-8", errors="replace")
    scheme = text.removeprefix(_COMMENT_PREFIX).partition(":")[0]
    if not text.startswith(_COMMENT_PREFIX) or scheme != CHECKSUM_SCHEME:
        raise _corrupt(
            path, f"its archive comment {text[:80]!r} is not a {CHECKSUM_SCHEME} checksum"
        )
    return text.removeprefix(_COMMENT_PREFIX)


def read_chunk(
    path: Path | str, *, require_checksum: bool = False
) -> tuple[dict[str, NDArray[Any]], bool]:
    """All arrays of the chunk file ``path``, checked against their checksum.

    Parameters
    ----------
    path:
        A file written by :func:`write_chunk`.
    require_checksum:
        Refuse a file without a checksum (its dataset records that chunks have one).

    Returns
    -------
    The arrays by name, and whether a checksum verified them (False: an old
    chunk, written before checksums existed).

    Raises
    ------
    CorruptDataError
        The file is not a readable archive (truncated, damaged), its arrays do
        not match its checksum, or it has none although ``require_checksum``.
    DataNotFoundError
        There is no such file.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"{path} is missing; rerun `tmpc data` to regenerate it")
    arrays: dict[str, NDArray[Any]] = {}
    try:
        with zipfile.ZipFile(path) as archive:
            comment = archive.comment
            for info in archive.infolist():
                if info.flag_bits & 0x1:  # tmpc never encrypts: a damaged header flag
                    raise zipfile.BadZipFile(f"member {info.filename} is marked encrypted")
                with archive.open(info) as member:
                    value = np.lib.format.read_array(member, allow_pickle=False)
                arrays[info.filename.removesuffix(".npy")] = value
    except PermissionError:
        raise  # not a damaged file: its message says what to fix
    except _READ_ERRORS as error:
        raise _corrupt(path, f"not a readable chunk archive ({error})") from error
    stored = _stored_checksum(path, comment)
    if stored is None:
        if require_checksum:
            reason = "it carries no checksum, although its dataset records chunk checksums"
            raise _corrupt(path, f"{reason} (was it rewritten by another program?)")
        return arrays, False
    if array_checksum(arrays) != stored:
        raise _corrupt(path, "its arrays do not match the checksum written with them")
    return arrays, True


def read_chunk_log(path: Path | str) -> dict[str, Any]:
    """The chunk log ``path`` (``chunk_<first>.json``), checked for what tmpc writes there.

    Raises :class:`DataNotFoundError` when it is missing and
    :class:`CorruptDataError` when it is not valid JSON, lacks one of
    :data:`LOG_KEYS`, or its per-instance lists disagree with ``stored``.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(
            f"{path}, the log of {path.with_suffix('.npz').name}, is missing; rerun `tmpc data` "
            "with the same arguments to regenerate the chunk and its log"
        )
    try:
        log = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as error:  # JSONDecodeError, UnicodeDecodeError
        raise _corrupt(path, f"not valid JSON ({error})") from error
    missing = [key for key in LOG_KEYS if key not in log] if isinstance(log, dict) else LOG_KEYS
    if missing:
        raise _corrupt(path, f"it lacks {', '.join(missing)}")
    lists = (log["failures"], log["solve_time"], log["solvers"])
    stored = log["stored"]
    if not all(isinstance(x, list) for x in lists) or not isinstance(stored, int):
        raise _corrupt(path, "failures, solve_time and solvers are not lists or stored not a count")
    if not len(log["solve_time"]) == len(log["solvers"]) == stored:
        raise _corrupt(path, f"its solve times and solvers do not list its {stored} instances")
    return log
