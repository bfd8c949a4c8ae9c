#!/usr/bin/env bash
# The test suite: `bash test.sh` (extra arguments go to pytest). Lint and type checks first.
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/setup_venv.sh --rllib
.venv/bin/ruff check .
.venv/bin/mypy
exec .venv/bin/python -m pytest -q "$@"
