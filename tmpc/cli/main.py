"""The ``tmpc`` command line: ``tmpc data | train | bench … | figures | report | reproduce``.

The commands and their settings dataclasses are listed in
:data:`tmpc.cli.commands.COMMANDS`; only the command that runs has its module
imported and its options generated.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from tmpc.cli.commands import COMMANDS, Command
from tmpc.errors import TmpcError

__all__ = ["COMMANDS", "main"]


def _build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tmpc", description="TransformerMPC reproduced: certified, faster MPC."
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    groups: dict[str, Any] = {}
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
    return parser


def _attach(parser: argparse.ArgumentParser, command: Command) -> None:
    command.add_arguments(parser)

    def handler(args: argparse.Namespace) -> int:
        return command.runner()(command.settings_from_args(args))

    parser.set_defaults(handler=handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tmpc`` command; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = _build_parser(argv)
        args = parser.parse_args(argv)
        return int(args.handler(args) or 0)
    except TmpcError as error:
        print(f"tmpc: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tmpc: interrupted; a rerun of the same command resumes", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
