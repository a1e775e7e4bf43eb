#!/usr/bin/env bash
# The README's two commands:
#   cmake/run.sh demo   install what is missing, build, run the demo
#   cmake/run.sh test   install what is missing, build, run the whole test suite
# and the long fuzzing run:
#   cmake/run.sh fuzz [SECONDS]   every libFuzzer target in turn, SECONDS each (default 600),
#                                 then tests/fuzz/corpus replaced by a minimal set with the same
#                                 coverage (seeds named regression-* are always kept)
# Idempotent: finished steps are skipped and say so.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${GYROFUSE_BUILD_DIR:-$root/build}"
jobs="${GYROFUSE_JOBS:-$(nproc)}"
log() { printf '[run] %s\n' "$*"; }

mode="${1:-}"
case "$mode" in
  demo|test|fuzz) ;;
  *) echo "usage: $0 demo|test|fuzz [SECONDS]" >&2; exit 2 ;;
esac

# The libFuzzer targets need clang and sanitizers: a second, small build of core and serialio.
build_fuzz() {
  fuzz="$build/fuzz"
  mkdir -p "$fuzz"
  cmake -S "$root" -B "$fuzz" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang \
    -DCMAKE_CXX_COMPILER=clang++ -DGYROFUSE_BUILD_FUZZ=ON -DGYROFUSE_FUZZ_SECONDS="${GYROFUSE_FUZZ_SECONDS:-60}" \
    >"$fuzz/configure.log" 2>&1 || { cat "$fuzz/configure.log" >&2; exit 1; }
  cmake --build "$fuzz" -j "$jobs"
}

if [ "$mode" = fuzz ]; then
  seconds="${2:-600}"
  case "$seconds" in ''|*[!0-9]*) echo "usage: $0 fuzz [SECONDS]" >&2; exit 2 ;; esac
  "$root/cmake/deps.sh"
  build_fuzz
  status=0
  for target in decoder archive csv euroc truth model simspec turntable spec; do
    corpus="$fuzz/tests/fuzz/corpus/$target" seeds="$root/tests/fuzz/corpus/$target"
    mkdir -p "$corpus"
    log "fuzzing $target for $seconds s on $jobs processes (ASan + UBSan)"
    (cd "$fuzz/tests/fuzz" && ./gyrofuse_fuzz_$target -fork="$jobs" -max_total_time="$seconds" -timeout=5 \
      -rss_limit_mb=2048 "$corpus" "$seeds" 2>&1 | tee "$fuzz/fuzz_$target.log" | grep -E '^#|DONE|ERROR|SUMMARY' | tail -n 3) || status=1
    # The repository keeps a minimal set with the same coverage (greedy set cover).
    minimal="$fuzz/minimal/$target"
    rm -rf "$minimal" && mkdir -p "$minimal"
    if "$fuzz/tests/fuzz/gyrofuse_fuzz_$target" -set_cover_merge=1 "$minimal" "$seeds" "$corpus" >"$fuzz/merge_$target.log" 2>&1; then
      find "$seeds" -type f ! -name 'regression-*' -delete && cp "$minimal"/* "$seeds"/
    else
      status=1
    fi
  done
  log "merged corpora: $(du -sh "$root/tests/fuzz/corpus" | cut -f1) in tests/fuzz/corpus (commit them if they grew)"
  exit "$status"
fi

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
    build_fuzz
    unset DISPLAY
    status=0
    (cd "$build" && ctest --output-on-failure --timeout 1800 -j "$jobs") || status=$?
    log "fuzzing every parser (ASan + UBSan), ${GYROFUSE_FUZZ_SECONDS:-60} s shared among the targets"
    (cd "$fuzz" && ctest --output-on-failure --timeout 600) || status=$?
    exit "$status"
    ;;
esac
