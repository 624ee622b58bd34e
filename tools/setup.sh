#!/usr/bin/env bash
# Sets up everything scan2sim and its tests need on a fresh Debian machine with Python 3.11
# (and 3.13 for Blender 5.2): system packages (reference parsers), .venv with scan2sim and its
# extras, and one venv per tested Blender with the bpy module (Blender as a Python module):
# .venv-blender (5.0, cp311), .venv-blender42 (4.2 LTS, cp311), .venv-blender52 (5.2 LTS, cp313).
# Safe to run again: it skips what is already there. Big wheels are kept in $SCAN2SIM_CACHE
# (default ~/.cache/scan2sim).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3.11}
BPY_VERSION=${BPY_VERSION:-5.0.1}
BPY_LTS_VERSION=${BPY_LTS_VERSION:-4.2.23}
BPY_NEW_LTS_VERSION=${BPY_NEW_LTS_VERSION:-5.2.4}
# Blender 5.1 and later run Python 3.13: pyenv's, or one on PATH.
PY313=${PYTHON313:-$(ls -d "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.13.*/bin/python3.13 2>/dev/null | tail -1)}
PY313=${PY313:-python3.13}
CACHE=${SCAN2SIM_CACHE:-$HOME/.cache/scan2sim}
mkdir -p "$CACHE/wheels"

need_apt=()
for pkg in libsdformat-dev liburdfdom-tools gcc g++ pkg-config libxml2-dev ffmpeg libxi6 libxxf86vm1 libxfixes3 libxrender1 libgl1 libxkbcommon0 libsm6; do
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
# MuJoCo's step loop in C (built on first use otherwise; cached per MuJoCo version) and
# the SDF scanner (against libxml2; cached per Python).
SCAN2SIM_CACHE="$CACHE" .venv/bin/python -m scan2sim.headless.engines.mujoco_native >/dev/null
SCAN2SIM_CACHE="$CACHE" .venv/bin/python -m scan2sim.exporters.sdf_native >/dev/null

# Each bpy venv has the numpy its Blender ships (1.26 up to 5.0, 2.x from 5.1), so scan2sim
# goes in without its own dependency resolution.
blender_venv() {
  local dir=$1 version=$2 python=$3 numpy=$4
  [ -f "$dir/.scan2sim-$(stamp)-$version" ] && return 0
  echo "setup: creating $dir with bpy $version (a ~400 MB wheel, cached in $CACHE/wheels)"
  [ -x "$dir/bin/python" ] || "$python" -m venv "$dir"
  "$dir/bin/pip" install -q --upgrade pip
  ls "$CACHE/wheels"/bpy-"$version"-*.whl >/dev/null 2>&1 || \
    "$dir/bin/pip" download -q --no-deps -d "$CACHE/wheels" "bpy==$version"
  "$dir/bin/pip" install -q --find-links "$CACHE/wheels" "bpy==$version" $numpy \
    lxml trimesh jsonschema pyyaml tqdm h5py pytest hypothesis
  "$dir/bin/pip" install -q --no-deps -e .
  SCAN2SIM_CACHE="$CACHE" "$dir/bin/python" -m scan2sim.exporters.sdf_native >/dev/null
  rm -f "$dir"/.scan2sim-*; touch "$dir/.scan2sim-$(stamp)-$version"
}

if [ "${SCAN2SIM_NO_BLENDER:-0}" != "1" ]; then
  blender_venv .venv-blender "$BPY_VERSION" "$PY" "numpy==1.26.4 scipy<1.16"
  blender_venv .venv-blender42 "$BPY_LTS_VERSION" "$PY" "numpy==1.26.4 scipy<1.16"
  blender_venv .venv-blender52 "$BPY_NEW_LTS_VERSION" "$PY313" "numpy<2.6 scipy"
fi
echo "setup: ready (.venv; .venv-blender: Blender $BPY_VERSION; .venv-blender42: Blender $BPY_LTS_VERSION;" \
     ".venv-blender52: Blender $BPY_NEW_LTS_VERSION)"
