"""The ``tmpc`` command line: ``tmpc data | train | bench … | figures | report | reproduce``.

The commands and their settings dataclasses are listed in
:data:`tmpc.cli.commands.COMMANDS`; only the command that runs has its module
imported and its options generated.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from tmpc.cli.commands import COMMANDS, Command
from tmpc.errors import TmpcError

__all__ = ["COMMANDS", "main", "script_main"]


def _build_parser(
    argv: Sequence[str],
) -> tuple[argparse.ArgumentParser, argparse.ArgumentParser | None]:
    """The ``tmpc`` parser and the sub-parser of the command ``argv`` names (None: none)."""
    parser = argparse.ArgumentParser(
        prog="tmpc", description="TransformerMPC reproduced: certified, faster MPC."
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    groups: dict[str, Any] = {}
    named: argparse.ArgumentParser | None = None
    for words, command in COMMANDS.items():
        where = commands
        if len(words) == 2:
            if words[0] not in groups:
                group = commands.add_parser(
                    words[0], help="benchmarks that print and write their tables"
                )
                groups[words[0]] = group.add_subparsers(
                    dest=words[0], metavar="BENCH", required=True
                )
            where = groups[words[0]]
        sub = where.add_parser(words[-1], help=command.help, description=command.help)
        if tuple(argv[: len(words)]) == words:
            _attach(sub, command)
            named = sub
    return parser, named


def _attach(parser: argparse.ArgumentParser, command: Command) -> None:
    command.add_arguments(parser)

    def handler(args: argparse.Namespace) -> int:
        return command.runner()(command.settings_from_args(args))

    parser.set_defaults(handler=handler)


def _run(parse: Callable[[], argparse.Namespace]) -> int:
    """Parse, run the command's handler; a tmpc error becomes its message and status 2."""
    try:
        args = parse()
        return int(args.handler(args) or 0)
    except TmpcError as error:
        print(f"tmpc: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tmpc: interrupted; a rerun of the same command resumes", file=sys.stderr)
        return 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tmpc`` command; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)

    def parse() -> argparse.Namespace:
        parser, command = _build_parser(argv)
        args, unknown = parser.parse_known_args(argv)
        if unknown:  # named with the usage of the command they were given to, not tmpc's
            (command or parser).error(f"unrecognized arguments: {' '.join(unknown)}")
        return args

    return _run(parse)


def script_main(
    words: tuple[str, ...], prog: str, argv: Sequence[str] | None = None, epilog: str = ""
) -> int:
    """One command run as a script of its own (``./reproduce.sh``): usage and errors under
    ``prog``, so that an unknown option lists the script's options; returns the exit status."""
    command = COMMANDS[words]

    def parse() -> argparse.Namespace:
        parser = argparse.ArgumentParser(prog=prog, description=command.help, epilog=epilog)
        _attach(parser, command)
        return parser.parse_args(sys.argv[1:] if argv is None else list(argv))

    return _run(parse)


if __name__ == "__main__":
    raise SystemExit(main())
