#!/usr/bin/env bash
# The README's test command: install (into .venv/), check the code with ruff, then
# run the default test suite (slow runs excluded). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/ruff check .
.venv/bin/python -m pytest -q "$@"
