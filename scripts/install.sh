#!/usr/bin/env bash
# Installs everything pneugym needs on a fresh Debian machine: the system libraries for
# headless (EGL/OSMesa) MuJoCo rendering, then the package itself with its test and
# training extras. Safe to run again; it skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
for pkg in libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri libosmesa6; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
    if command -v apt-get >/dev/null 2>&1; then
        SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
        $SUDO apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
    else
        echo "warning: cannot install ${need_apt[*]} (no apt-get); offscreen rendering may fail" >&2
    fi
fi

# torch is pinned to the CPU wheel (see pyproject.toml); the constraint keeps any
# dependency from pulling a CUDA build.
python -m pip install -q --disable-pip-version-check -e ".[test,train,video,ray]" -c scripts/constraints.txt
