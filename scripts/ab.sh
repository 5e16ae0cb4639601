#!/usr/bin/env bash
# This working tree's tiny_bvh.h against the one at a git revision, in one program (tinybvh_bench_ab:
# the same rays, alternating chunks; see bench/README.md). Builds in build-ab/ (Release).
#   scripts/ab.sh                          against HEAD, default scenes, layouts and rays
#   scripts/ab.sh HEAD~3 --layouts BVH8_CPU --rays primary --scene bunny
#   scripts/ab.sh HEAD --passes 9          (an A/A check: on a clean tree, speedups near 1)
# The first argument is the revision unless it starts with "-" (then HEAD); the rest go to
# tinybvh_bench_ab. Exits with its status (1: the two versions' results differ).
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

REV=HEAD
if [[ $# -gt 0 && "$1" != -* ]]; then REV=$1; shift; fi
BUILD=${BUILD:-build-ab}
mkdir -p "$BUILD/baseline"
git show "$REV:tiny_bvh.h" > "$BUILD/baseline/tiny_bvh.h" || { echo "scripts/ab.sh: no tiny_bvh.h at $REV" >&2; exit 2; }
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DTINYBVH_AB_BASELINE="$PWD/$BUILD/baseline" >/dev/null || exit 2
cmake --build "$BUILD" -j"$(nproc 2>/dev/null || echo 2)" --target tinybvh_bench_ab >/dev/null || exit 2
echo "baseline: tiny_bvh.h at $REV ($(git rev-parse --short "$REV"))"
"$BUILD"/bench/tinybvh_bench_ab "$@"
