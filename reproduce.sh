#!/usr/bin/env bash
# Regenerates every dataset, model, result CSV, figure and paper/report.md.
#
#   ./reproduce.sh            the full run (configs/paper.yaml), outputs in the repository
#   ./reproduce.sh --smoke    the reduced run CI does (configs/smoke.yaml), outputs in runs/smoke
#   ./reproduce.sh --force sweep figures report    rerun stages even if up to date
#
# Finished stages are skipped on a rerun unless their inputs changed (see tmpc/cli/reproduce.py).
set -euo pipefail
cd "$(dirname "$0")"
if [ -z "${VIRTUAL_ENV:-}" ] && [ -f .venv/bin/activate ]; then
    . .venv/bin/activate
fi
export MPLBACKEND=Agg
exec python -m tmpc.cli.reproduce "$@"
