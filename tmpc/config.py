"""Settings and typed configs: dataclasses filled from YAML files and the CLI.

* :func:`data_dir` — the one setting that locates the reference data
  (environment variable ``TMPC_DATA_DIR``, default the repository's ``data/``
  folder, which ships the Atlas QP, the Crazyflie A/B and qpbenchmark's MPC
  problems with their ``PROVENANCE.md`` files).
* :func:`progress_bar` — every progress bar: shown on a terminal only, never in a log.
* :func:`from_dict` — build a config dataclass from a mapping, rejecting
  unknown fields and values of the wrong type with a clear message.
* :func:`apply_overrides` — ``dataclasses.replace`` with the same checks, for
  ``key=value`` overrides on the command line.
* :func:`load_yaml` / :func:`to_dict` — the YAML side.
* :func:`add_dataclass_arguments` / :func:`dataclass_from_args` — the command-line
  side: one option per field (help text from the class's ``Attributes``
  section, :func:`field_docs`), and the dataclass back from the parsed options.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import os
import re
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from tmpc.errors import ConfigError, DataNotFoundError

__all__ = [
    "DATA_DIR_ENV",
    "DEFAULT_DATA_DIR",
    "REPO_ROOT",
    "add_dataclass_arguments",
    "apply_overrides",
    "data_dir",
    "dataclass_from_args",
    "field_docs",
    "from_dict",
    "load_yaml",
    "parse_override",
    "progress_bar",
    "reference_file",
    "to_dict",
]

#: Environment variable naming the reference-data directory.
DATA_DIR_ENV = "TMPC_DATA_DIR"
#: The repository root (the folder holding ``pyproject.toml``) for a source checkout.
REPO_ROOT = Path(__file__).resolve().parents[1]
#: The reference data shipped with the repository (used when ``TMPC_DATA_DIR`` is unset).
DEFAULT_DATA_DIR = REPO_ROOT / "data"

T = TypeVar("T")


def data_dir() -> Path:
    """The reference-data directory: ``$TMPC_DATA_DIR``, or the repository's ``data/``."""
    configured = os.environ.get(DATA_DIR_ENV)
    return Path(configured).expanduser() if configured else DEFAULT_DATA_DIR


def progress_bar(iterable: Any = None, *, quiet: bool = False, **options: Any) -> Any:
    """``tqdm(iterable, **options)``, disabled with ``quiet`` or off a TTY (no ``\\r`` in logs)."""
    from tqdm import tqdm

    stream = options.get("file") or sys.stderr
    shown = not quiet and bool(getattr(stream, "isatty", lambda: False)())
    return tqdm(iterable, disable=not shown, **options)


def reference_file(*parts: str, directory: Path | str | None = None) -> Path:
    """Path of a reference-data file, or :class:`DataNotFoundError` saying where to find it."""
    root = Path(directory) if directory is not None else data_dir()
    path = root.joinpath(*parts)
    if path.exists():
        return path
    configured = os.environ.get(DATA_DIR_ENV)
    if directory is not None:
        where = f"the folder {root} given to this call"
    elif configured:
        where = f"${DATA_DIR_ENV}={configured}"
    else:
        where = f"the default {DEFAULT_DATA_DIR}"
    if directory is None and not configured and not DEFAULT_DATA_DIR.is_dir():
        hint = (
            "this tmpc is installed without its source checkout, so no data/ folder lies "
            "beside it. Clone the tmpc repository and set "
            f"{DATA_DIR_ENV}=<clone>/data, or install tmpc editable from the clone "
            "(pip install -e .)"
        )
    else:
        hint = (
            "the file is missing from that folder; restore it from the tmpc repository's "
            f"data/ folder (see the PROVENANCE.md beside it) or point {DATA_DIR_ENV} at a "
            "folder that has it"
        )
    raise DataNotFoundError(f"reference data file {path} not found in {where}: {hint}")


def to_dict(config: Any) -> dict[str, Any]:
    """A config dataclass as plain data (paths and tuples become str and lists)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, Path):
            return str(value)
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if hasattr(value, "tolist"):
            return value.tolist()
        return value

    return typing.cast(dict[str, Any], plain(config))


def from_dict(cls: type[T], values: Mapping[str, Any], *, where: str = "") -> T:
    """Build the dataclass ``cls`` from ``values``, checking names and types."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    label = where or cls.__name__
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(
            f"{label}: unknown field(s) {', '.join(unknown)}; known fields: {', '.join(fields)}"
        )
    hints = typing.get_type_hints(cls)
    converted = {
        name: _convert(value, hints[name], f"{label}.{name}") for name, value in values.items()
    }
    try:
        return cls(**converted)
    except (TypeError, ValueError) as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(f"{label}: {error}") from error


def apply_overrides(config: T, overrides: Mapping[str, Any], *, where: str = "") -> T:
    """A copy of the dataclass ``config`` with ``overrides`` applied and checked."""
    values = {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(config)  # type: ignore[arg-type]
        if f.init
    }
    unknown = sorted(set(overrides) - set(values))
    if unknown:
        raise ConfigError(
            f"{where or type(config).__name__}: unknown override(s) {', '.join(unknown)}; "
            f"known fields: {', '.join(values)}"
        )
    values.update(overrides)
    return from_dict(type(config), values, where=where)


def load_yaml(path: Path | str) -> dict[str, Any]:
    """Read a YAML mapping, or a clear error."""
    import yaml

    path = Path(path)
    if not path.exists():
        raise DataNotFoundError(f"config file {path} not found")
    try:
        content = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise ConfigError(f"{path} is not valid YAML: {error}") from error
    if not isinstance(content, dict):
        raise ConfigError(f"{path} must hold a mapping at top level, not {type(content).__name__}")
    return content


def parse_override(text: str) -> tuple[str, Any]:
    """``"horizon=20"`` → ``("horizon", 20)``; the value is read as YAML."""
    import yaml

    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r} must read key=value, e.g. horizon=20")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as error:
        raise ConfigError(f"override {text!r}: cannot read the value: {error}") from error
    return key.strip(), value


def field_docs(cls: type) -> dict[str, str]:
    """Each field's description, read from the ``Attributes`` sections of ``cls`` and its bases."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        text = klass.__dict__.get("__doc__")
        docs.update(_attributes_section(text) if isinstance(text, str) else {})
    return docs


def _attributes_section(text: str) -> dict[str, str]:
    """``{name: description}`` of the NumPy-style ``Attributes`` section of a docstring."""
    lines = inspect.cleandoc(text).splitlines()
    docs: dict[str, str] = {}
    name, inside = "", False
    for line, below in zip(lines, [*lines[1:], ""], strict=True):
        if below.strip() and not below.strip().strip("-"):  # ``line`` is a section heading
            inside, name = line.strip() == "Attributes", ""
        elif not inside or not line.strip().strip("-"):
            continue
        elif not line[0].isspace():
            name = line.partition(":")[0].strip()
            docs[name] = ""
        elif name:
            docs[name] = f"{docs[name]} {line.strip()}".strip()
    return docs


class _Items(argparse.Action):
    """The value of a tuple field: words, comma-separated or not (``''`` gives none)."""

    def __init__(self, *args: Any, item_type: Any = str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.item_type = item_type

    def __call__(self, parser: Any, namespace: Any, values: Any, option: Any = None) -> None:
        words = [word.strip() for value in values for word in str(value).split(",")]
        try:
            items = [self.item_type(word) for word in words if word]
        except ValueError as error:
            raise argparse.ArgumentError(self, str(error)) from error
        setattr(namespace, self.dest, items)


def _option_kind(hint: Any) -> dict[str, Any] | None:
    """``add_argument`` keywords for a field of type ``hint`` (None: not on the command line)."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and len(args) == 1:
        return _option_kind(args[0])
    origin = typing.get_origin(hint)
    if hint is bool:
        return {"action": argparse.BooleanOptionalAction}
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return {"nargs": "*", "action": _Items, "item_type": args[0]}
    if origin is dict:
        return {"action": "append", "metavar": "KEY=VALUE"}
    if origin is typing.Literal:
        return {"choices": args, "type": type(args[0])}
    if hint in (int, float, str, Path):
        return {"type": hint}
    return None


def add_dataclass_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    aliases: Mapping[str, tuple[str, ...]] | None = None,
) -> None:
    """One option ``--field-name`` (plus ``aliases[field]``) per field of the dataclass ``cls``.

    Help texts are the fields' documentation (:func:`field_docs`) and defaults.
    Booleans get ``--x`` / ``--no-x``; a tuple takes several values, each of
    which may be comma-separated; a mapping takes repeated ``KEY=VALUE``
    (merged into the file's mapping by :func:`dataclass_from_args`). Options
    not given are absent from the parsed namespace, so that they override only
    what they name. Nested dataclass fields are left to YAML.
    """
    docs, hints = field_docs(cls), typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind = _option_kind(hints[f.name]) if f.init else None
        if kind is None:
            continue
        doc = docs.get(f.name, "")
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            doc += " (required)"
        elif "default" not in doc:  # the documentation may say it better
            value = f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
            doc += f" (default {_plain(value)})"
        text = _help_text(doc)
        flags = ["--" + f.name.replace("_", "-"), *(aliases or {}).get(f.name, ())]
        parser.add_argument(*flags, dest=f.name, default=argparse.SUPPRESS, help=text, **kind)


def _plain(value: Any) -> Any:
    """A default as the help text shows it."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, tuple | list):
        return ",".join(map(str, value)) or "none"
    return "none" if value is None or value == {} else value


def _help_text(doc: str) -> str:
    """A field's documentation without reST markup, ``%`` escaped for argparse."""
    doc = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc).replace("``", "")
    return doc.replace("%", "%%")


def dataclass_from_args(
    cls: type[T], args: argparse.Namespace, values: Mapping[str, Any] | None = None, where: str = ""
) -> T:
    """The dataclass ``cls`` from ``values`` (e.g. a YAML file) updated by the parsed options.

    Options absent from ``args`` leave the value alone; ``KEY=VALUE`` options of
    a mapping field are read by :func:`parse_override` and merged into it. A
    missing required field raises :class:`ConfigError` naming its option.
    """
    merged = dict(values or {})
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if not f.init or not hasattr(args, f.name):
            continue
        given = getattr(args, f.name)
        if typing.get_origin(hints[f.name]) is dict:
            base = merged.get(f.name) or {}
            if not isinstance(base, Mapping):
                raise ConfigError(f"{where or cls.__name__}.{f.name} must be a mapping")
            given = {**base, **dict(parse_override(text) for text in given)}
        merged[f.name] = given
    missing = [
        "--" + f.name.replace("_", "-")
        for f in dataclasses.fields(cls)  # type: ignore[arg-type]
        if f.init and f.name not in merged
        and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]  # fmt: skip
    if missing:
        raise ConfigError(f"{where or cls.__name__}: give {', '.join(missing)}")
    return from_dict(cls, merged, where=where)


def _convert(value: Any, hint: Any, label: str) -> Any:
    """Check ``value`` against the type ``hint``, converting the lossless cases."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _convert(value, arg, label)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(errors[0] if errors else f"{label}: bad value {value!r}")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{label} must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{label}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{label} must have {len(args)} entries, got {len(value)}")
        return tuple(
            _convert(v, a, f"{label}[{i}]")
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is list:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{label} must be a list, got {value!r}")
        return [_convert(v, args[0], f"{label}[{i}]") for i, v in enumerate(value)]
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{label} must be one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{label} must be a mapping, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if isinstance(value, hint):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{label} must be a mapping of {hint.__name__} fields")
        return from_dict(hint, value, where=label)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{label} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{label} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{label} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{label} must be a string, got {value!r}")
        return value
    if hint is Path:
        if not isinstance(value, str | Path):
            raise ConfigError(f"{label} must be a path, got {value!r}")
        return Path(value)
    return value
