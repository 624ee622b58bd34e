#!/usr/bin/env bash
# Sets up everything scan2sim and its tests need on a fresh Debian machine with Python 3.11:
# system packages (reference parsers), .venv with scan2sim and its extras, and .venv-blender
# with the bpy module (Blender as a Python module, cp311 only). Safe to run again: it skips
# what is already there. Big wheels are kept in $SCAN2SIM_CACHE (default ~/.cache/scan2sim).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3.11}
BPY_VERSION=${BPY_VERSION:-5.0.1}
CACHE=${SCAN2SIM_CACHE:-$HOME/.cache/scan2sim}
mkdir -p "$CACHE/wheels"

need_apt=()
for pkg in libsdformat-dev liburdfdom-tools g++ pkg-config ffmpeg libxi6 libxxf86vm1 libxfixes3 libxrender1 libgl1 libxkbcommon0 libsm6; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${need_apt[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need_apt[@]}" >/dev/null
fi

stamp() { sha1sum pyproject.toml tools/setup.sh | sha1sum | cut -c1-12; }

if [ ! -f .venv/.scan2sim-$(stamp) ]; then
  echo "setup: creating .venv"
  [ -x .venv/bin/python ] || "$PY" -m venv .venv
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -e ".[mesh,sim,test]"
  rm -f .venv/.scan2sim-*; touch .venv/.scan2sim-$(stamp)
fi

if [ "${SCAN2SIM_NO_BLENDER:-0}" != "1" ] && [ ! -f .venv-blender/.scan2sim-$(stamp)-$BPY_VERSION ]; then
  echo "setup: creating .venv-blender with bpy $BPY_VERSION (a 375 MB wheel, cached in $CACHE/wheels)"
  [ -x .venv-blender/bin/python ] || "$PY" -m venv .venv-blender
  .venv-blender/bin/pip install -q --upgrade pip
  ls "$CACHE/wheels"/bpy-"$BPY_VERSION"-*.whl >/dev/null 2>&1 || \
    .venv-blender/bin/pip download -q --no-deps -d "$CACHE/wheels" "bpy==$BPY_VERSION"
  .venv-blender/bin/pip install -q --find-links "$CACHE/wheels" "bpy==$BPY_VERSION"
  .venv-blender/bin/pip install -q -e ".[mesh,test]" h5py
  rm -f .venv-blender/.scan2sim-*; touch .venv-blender/.scan2sim-$(stamp)-$BPY_VERSION
fi
echo "setup: ready (.venv, .venv-blender)"
