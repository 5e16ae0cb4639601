#!/usr/bin/env bash
# The test command: installs missing Debian packages, then
#   1. Release build in build/ (tests, examples, benchmarks) and every ctest;
#   2. Debug build with AddressSanitizer + UndefinedBehaviorSanitizer in build-asan/ (no examples or
#      benchmarks, of the configuration tests only the scalar no_simd and all_off; -g1: line tables,
#      enough for the sanitizers' stack traces, at half the compile time of -g) and the ctests
#      labelled "unit", with TINYBVH_TEST_RAYS=20000 to keep them short.
# Runs every stage it can, prints a summary, and exits non-zero if anything failed.
# Runnable from any folder. Extra arguments are passed to both cmake configure steps.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

JOBS="$(nproc 2>/dev/null || echo 2)"
T0=$SECONDS
NAMES=(); RESULTS=(); TIMES=()
FAILED=0

# stage NAME COMMAND...: runs the command, records ok/FAILED and its duration.
stage() {
  local name="$1"; shift
  local t=$SECONDS rc=0
  echo
  echo "==== $name: $*"
  "$@" || rc=$?
  NAMES+=("$name"); TIMES+=($((SECONDS - t)))
  if [ "$rc" -eq 0 ]; then RESULTS+=("ok"); else RESULTS+=("FAILED (exit $rc)"); FAILED=1; fi
  return "$rc"
}
skip() { NAMES+=("$1"); TIMES+=(0); RESULTS+=("skipped (an earlier stage failed)"); }

stage "setup" bash scripts/setup.sh || { echo "setup failed"; exit 1; }

# 1. Release
if stage "configure build (Release)" cmake -S . -B build -DCMAKE_BUILD_TYPE=Release "$@" &&
   stage "build build" cmake --build build -j"$JOBS"; then
  stage "ctest build (all tests)" ctest --test-dir build -j"$JOBS" --output-on-failure --no-tests=error
else
  skip "ctest build (all tests)"
fi

# 2. Sanitizers
SAN_FLAGS="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -O1"
if stage "configure build-asan (Debug, ASan+UBSan)" cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=Debug \
       "-DCMAKE_CXX_FLAGS=$SAN_FLAGS" -DCMAKE_CXX_FLAGS_DEBUG=-g1 -DTINYBVH_BUILD_BENCH=OFF -DTINYBVH_BUILD_EXAMPLES=OFF \
       "-DTINYBVH_TEST_CONFIGS=no_simd;all_off" "$@" &&
   stage "build build-asan" cmake --build build-asan -j"$JOBS"; then
  stage "ctest build-asan (label unit)" env TINYBVH_TEST_RAYS=20000 \
        ASAN_OPTIONS=detect_leaks=1:halt_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
        ctest --test-dir build-asan -j"$JOBS" -L unit --output-on-failure --no-tests=error
else
  skip "ctest build-asan (label unit)"
fi

echo
echo "==== summary"
for i in "${!NAMES[@]}"; do
  printf '  %-42s %-28s %4ss\n' "${NAMES[$i]}" "${RESULTS[$i]}" "${TIMES[$i]}"
done
TOTAL=$((SECONDS - T0))
if [ "$FAILED" -eq 0 ]; then
  echo "==== ALL PASSED in ${TOTAL}s"
else
  echo "==== FAILED (see above) after ${TOTAL}s"
fi
exit "$FAILED"
