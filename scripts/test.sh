#!/usr/bin/env bash
# The README's test command: install, then run the default test suite (slow runs excluded).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
python -m pytest -q "$@"
