#!/usr/bin/env bash
# The full benchmark: builds tinybvh_bench (Release, in build/), runs it on every shared scene plus
# the large voxel scene, and writes docs/bench/results.{csv,json,png} and docs/bench/table.md (the
# table the README shows). Exits with tinybvh_bench's status (1: a system disagrees with Embree).
#   scripts/bench.sh                      everything (several minutes)
#   scripts/bench.sh --repeat 3           extra tinybvh_bench flags are passed on
#   scripts/bench.sh --scene teapot ...   ... and --scene replaces the default scene list
# Timings need an otherwise idle machine; the header of every output names the machine.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

BUILD=${BUILD:-build}
OUT=docs/bench
bash scripts/setup.sh || exit 1
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release >/dev/null || exit 1
cmake --build "$BUILD" -j"$(nproc 2>/dev/null || echo 2)" --target tinybvh_bench || exit 1
mkdir -p "$OUT"

ARGS=("$@")
if [[ " $* " != *" --scene "* ]]; then
  SCENES=()
  for f in "${TINYBVH_SHARED:-../shared}"/scenes/*.obj; do SCENES+=("$(basename "$f" .obj)"); done
  # the large scene: floating256 meshed into 2 triangles per exposed voxel face (738k triangles),
  # and the same surface with every face split into 2 x 2 quads (2.95M triangles)
  ARGS=(--scene "${SCENES[@]}" voxel:floating256 voxel:floating256:2 "$@")
fi

"$BUILD"/bench/tinybvh_bench "${ARGS[@]}" --csv "$OUT/results.csv" --json "$OUT/results.json" \
  --md "$OUT/table.md" | tee "$OUT/results.txt"
rc=${PIPESTATUS[0]}
if [ -x build-venv/bin/python ]; then
  build-venv/bin/python bench/plot.py "$OUT/results.csv" "$OUT/results.png" || echo "bench.sh: plot failed"
else
  echo "bench.sh: no build-venv (run scripts/setup.sh); skipping the PNG"
fi
echo "bench.sh: wrote $OUT/results.{txt,csv,json,png} and $OUT/table.md (tinybvh_bench exit $rc)"
exit "$rc"
