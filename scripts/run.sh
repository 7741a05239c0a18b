#!/usr/bin/env bash
# The README's main job: install, then roll out one episode of the default environment
# and write a video and a plot to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
mkdir -p out
pneugym rollout --video out/rollout.mp4 --plot out/rollout.png "$@"
