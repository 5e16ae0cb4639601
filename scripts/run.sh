#!/usr/bin/env bash
# The main command: installs missing Debian packages, configures build/ (Release), builds only the
# program below, and runs it headless. Now: the voxel renderer (examples/voxel), which path traces the
# viking scene (128^3 voxels) to out/voxel.png and prints its speed (Mrays/s).
# To run another program, change TARGET, BINARY and ARGS. Extra arguments go to the program.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

TARGET=voxel                         # the CMake target to build
BINARY=build/examples/voxel/voxel    # where the build puts it
ARGS=(--scene viking --mode pt --spp 4 --frames 16 --out out/voxel.png)  # its arguments

bash scripts/setup.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc 2>/dev/null || echo 2)" --target "$TARGET"
mkdir -p out
"$BINARY" "${ARGS[@]}" "$@"
