#!/usr/bin/env bash
# The README's two commands:
#   cmake/run.sh demo   install what is missing, build, run the demo
#   cmake/run.sh test   install what is missing, build, run the whole test suite
# Idempotent: finished steps are skipped and say so.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${GYROFUSE_BUILD_DIR:-$root/build}"
jobs="${GYROFUSE_JOBS:-$(nproc)}"
log() { printf '[run] %s\n' "$*"; }

mode="${1:-}"
case "$mode" in
  demo|test) ;;
  *) echo "usage: $0 demo|test" >&2; exit 2 ;;
esac

"$root/cmake/deps.sh"

if [ -f "$build/CMakeCache.txt" ]; then
  log "build directory $build already configured; re-checking"
fi
mkdir -p "$build"
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DGYROFUSE_BUILD_TESTS=ON -DGYROFUSE_BUILD_BENCHMARKS=ON >"$build/configure.log" 2>&1 ||
  { cat "$build/configure.log" >&2; exit 1; }

case "$mode" in
  demo)
    cmake --build "$build" --target gyrofuse -j "$jobs"
    unset DISPLAY
    "$build/app/gyrofuse" demo --out "$root/demo-out"
    ;;
  test)
    cmake --build "$build" -j "$jobs"
    # The libFuzzer target needs clang and sanitizers: a second, small build of core and serialio.
    fuzz="$build/fuzz"
    mkdir -p "$fuzz"
    cmake -S "$root" -B "$fuzz" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang \
      -DCMAKE_CXX_COMPILER=clang++ -DGYROFUSE_BUILD_FUZZ=ON -DGYROFUSE_FUZZ_SECONDS="${GYROFUSE_FUZZ_SECONDS:-60}" \
      >"$fuzz/configure.log" 2>&1 || { cat "$fuzz/configure.log" >&2; exit 1; }
    cmake --build "$fuzz" -j "$jobs"
    unset DISPLAY
    status=0
    (cd "$build" && ctest --output-on-failure --timeout 1800 -j "$jobs") || status=$?
    log "fuzzing the decoder and the archive reader (ASan + UBSan) for ${GYROFUSE_FUZZ_SECONDS:-60} s"
    (cd "$fuzz" && ctest --output-on-failure --timeout 600) || status=$?
    exit "$status"
    ;;
esac
