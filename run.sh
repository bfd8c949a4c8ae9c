#!/usr/bin/env bash
# The main job: `bash run.sh` (extra arguments go to the `regen` command line). Relative
# paths in them are the caller's: the command runs in the directory it is called from.
set -euo pipefail
root="$(cd "$(dirname "$0")" && pwd)"
bash "$root/scripts/setup_venv.sh"
if [ "$#" -eq 0 ]; then set -- reproduce --out results; fi
exec "$root/.venv/bin/regen" "$@"
