#!/usr/bin/env bash
# Create .venv and install the project with every extra, pinned by constraints.txt.
# Re-runs only when pyproject.toml or constraints.txt changed since the last install.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-}"
if [ -z "$PY" ]; then
  for cand in python3.11 python3; do command -v "$cand" >/dev/null 2>&1 && { PY="$cand"; break; }; done
fi
[ -n "$PY" ] || { echo "error: Python 3.11 not found (set PYTHON=/path/to/python3.11)" >&2; exit 1; }
stamp=".venv/.installed-$(cat pyproject.toml constraints.txt | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  [ -x .venv/bin/python ] || "$PY" -m venv .venv
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -c constraints.txt -e ".[train,data,dev]"
  rm -f .venv/.installed-*
  touch "$stamp"
fi
# RLlib pins its own gymnasium, so its smoke test (tests/test_rllib.py) runs in a venv of its
# own, pinned by constraints-rllib.txt: made with --rllib (test.sh passes it; run.sh does not
# need it). REGEN_NO_RLLIB=1 skips it even then (the test then skips).
rstamp=".venv-rllib/.installed-$(cat pyproject.toml constraints-rllib.txt | sha256sum | cut -c1-16)"
if [ "${1:-}" = "--rllib" ] && [ -z "${REGEN_NO_RLLIB:-}" ] && [ ! -f "$rstamp" ]; then
  [ -x .venv-rllib/bin/python ] || "$PY" -m venv .venv-rllib
  .venv-rllib/bin/python -m pip install --quiet --upgrade pip
  .venv-rllib/bin/python -m pip install --quiet -c constraints-rllib.txt -e ".[rllib]"
  rm -f .venv-rllib/.installed-*
  touch "$rstamp"
fi
