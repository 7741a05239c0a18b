#!/usr/bin/env bash
# The README's main job: install (into .venv/), then roll out one episode of the default
# environment and write a video and a plot to out/. Extra arguments go to `pneugym rollout`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
mkdir -p out
.venv/bin/pneugym rollout --video out/rollout.mp4 --plot out/rollout.png "$@"
