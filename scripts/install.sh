#!/usr/bin/env bash
# Installs everything pneugym needs on a fresh Debian machine: the system libraries for
# headless (EGL/OSMesa) MuJoCo rendering and for virtual environments, then the package
# itself with its test and training extras into a virtual environment, .venv/ (system
# pip on Debian refuses installs: PEP 668). Safe to run again; it skips what is there.
# PNEUGYM_PYTHON picks the interpreter that makes the environment (default: python3).
set -euo pipefail
cd "$(dirname "$0")/.."

PY="${PNEUGYM_PYTHON:-python3}"
VENV=.venv

apt_install() {
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "warning: cannot install $* (no apt-get)" >&2
        return 1
    fi
    local sudo=""
    [ "$(id -u)" -ne 0 ] && sudo="sudo"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "$@" >/dev/null
}

need_apt=()
if command -v dpkg >/dev/null 2>&1; then
    for pkg in libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri libosmesa6; do
        dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
    done
fi
if [ ${#need_apt[@]} -gt 0 ]; then
    apt_install "${need_apt[@]}" || echo "warning: offscreen rendering may fail" >&2
fi

if [ ! -x "$VENV/bin/python" ]; then
    if ! "$PY" -m venv "$VENV" >/dev/null 2>&1; then
        # Debian splits venv/ensurepip into python3-venv (python3.X-venv on some releases).
        rm -rf "$VENV"
        ver=$("$PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
        apt_install python3-venv "python${ver}-venv" || apt_install python3-venv
        "$PY" -m venv "$VENV"
    fi
fi

# torch is pinned to the CPU wheel (see pyproject.toml); the constraint keeps any
# dependency from pulling a CUDA build.
"$VENV/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip >/dev/null 2>&1 || true
"$VENV/bin/python" -m pip install -q --disable-pip-version-check \
    -e ".[test,train,video,ray]" -c scripts/constraints.txt
