#!/usr/bin/env bash
# Installs the Debian packages tinybvh's tests, examples and benchmarks need, only when missing.
# Idempotent: a second run does nothing. Needs root (or sudo) only when something is missing.
set -euo pipefail
PKGS=(build-essential cmake pkg-config zlib1g-dev libgtest-dev googletest
      libembree-dev libglfw3-dev libopenimageio-dev libtinyobjloader-dev
      pocl-opencl-icd ocl-icd-opencl-dev opencl-headers python3-venv
      xvfb xauth libgl1-mesa-dri)  # the last three: the voxel window's check under Xvfb (no display needed)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all packages present"
fi

# bench/plot.py draws with matplotlib from PyPI, in a git-ignored virtual environment (build-venv/).
VENV="$(dirname "${BASH_SOURCE[0]}")/../build-venv"
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import matplotlib" 2>/dev/null; then
  echo "setup: creating $VENV with matplotlib"
  python3 -m venv "$VENV" && "$VENV/bin/pip" install -q matplotlib ||
    echo "setup: WARNING: no matplotlib venv; scripts/bench.sh will skip the PNG chart"
else
  echo "setup: matplotlib venv present"
fi
