"""The ``tmpc`` command line: ``tmpc data | train | bench … | figures | report``.

Each command lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; the module is imported only when its command runs, so
``tmpc data`` does not pay for PyTorch and a broken optional part does not
break the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from tmpc.errors import TmpcError

__all__ = ["COMMANDS", "main"]

#: command → (module, one-line help). ``bench`` has sub-commands.
COMMANDS: dict[str, tuple[str, str]] = {
    "data": ("tmpc.cli.data", "sample θ, solve and certify, write a dataset"),
    "train": ("tmpc.cli.train", "train an active-set / warm-start model or a baseline"),
    "figures": ("tmpc.outputs.figures", "draw the paper's figures from the result CSVs"),
    "report": ("tmpc.outputs.report", "write paper/report.md from the result CSVs"),
    "reproduce": ("tmpc.cli.reproduce", "every dataset, model, CSV, figure and the report"),
}
BENCH: dict[str, tuple[str, str]] = {
    "solvers": (
        "tmpc.experiments.conformance",
        "the 62 qpbenchmark MPC problems with every solver",
    ),
    "inference": ("tmpc.experiments.inference", "latency of the deployed predictors"),
    "sweep": ("tmpc.experiments.sweep", "7 solvers x 3 robots: full vs TransformerMPC"),
    "nmpc": ("tmpc.experiments.nmpc", "nonlinear MPC among K obstacles: full, reduced, merged"),
    "closedloop": ("tmpc.experiments.closed_loop", "closed loops of full MPC vs TransformerMPC"),
}


def _build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tmpc", description="TransformerMPC reproduced: certified, faster MPC."
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    wanted = argv[0] if argv else None
    for name, (module, help_text) in COMMANDS.items():
        sub = commands.add_parser(name, help=help_text, description=help_text)
        if name == wanted:
            _attach(sub, module)
    bench = commands.add_parser("bench", help="benchmarks that print and write their figures")
    benches = bench.add_subparsers(dest="bench", metavar="BENCH", required=True)
    wanted_bench = argv[1] if wanted == "bench" and len(argv) > 1 else None
    for name, (module, help_text) in BENCH.items():
        sub = benches.add_parser(name, help=help_text, description=help_text)
        if name == wanted_bench:
            _attach(sub, module)
    return parser


def _attach(parser: argparse.ArgumentParser, module_name: str) -> None:
    module = importlib.import_module(module_name)
    module.add_arguments(parser)
    parser.set_defaults(handler=module.run)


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
