#!/usr/bin/env bash
# The README's two commands:
#   cmake/run.sh demo   install what is missing, build, run the demo
#   cmake/run.sh test   install what is missing, build, run the whole test suite
# the Debian package for bench PCs:
#   cmake/run.sh package   build/gyrofuse_<version>_amd64.deb (docs/install.md)
# and the long fuzzing run:
#   cmake/run.sh fuzz [SECONDS | --runs N] [--export-seeds] [TARGET...]
#                                 every libFuzzer target (or the ones named) in turn, for SECONDS
#                                 each (default 600) or for N executions each, growing a working
#                                 corpus outside the checkout (GYROFUSE_FUZZ_CORPUS, default
#                                 /var/cache/gyrofuse/fuzz-corpus), which is then minimised;
#                                 --export-seeds also writes it, minimised with the seeds, as
#                                 tests/fuzz/seeds/TARGET_seed_corpus.zip
# Idempotent: finished steps are skipped and say so.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${GYROFUSE_BUILD_DIR:-$root/build}"
jobs="${GYROFUSE_JOBS:-$(nproc)}"
log() { printf '[run] %s\n' "$*"; }
# shellcheck source=cmake/progress.sh
. "$root/cmake/progress.sh"

mode="${1:-}"
case "$mode" in
  demo|test|package|fuzz) ;;
  *) echo "usage: $0 demo|test|package|fuzz [SECONDS | --runs N] [TARGET...]" >&2; exit 2 ;;
esac

# The libFuzzer targets need clang and sanitizers: a second, small build of core and serialio.
build_fuzz() {
  fuzz="$build/fuzz"
  mkdir -p "$fuzz"
  cmake -S "$root" -B "$fuzz" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang \
    -DCMAKE_CXX_COMPILER=clang++ -DGYROFUSE_BUILD_FUZZ=ON -DGYROFUSE_FUZZ_SECONDS="${GYROFUSE_FUZZ_SECONDS:-60}" \
    >"$fuzz/configure.log" 2>&1 || { cat "$fuzz/configure.log" >&2; exit 1; }
  run_logged "$fuzz/build.log" "fuzz build" cmake --build "$fuzz" -j "$jobs"
}

# The parser targets hand each input to its parser as a file (tests/fuzz/fuzz_file.hpp): on tmpfs
# that runs about 3 times as many executions per second as on a disk-backed /tmp.
fuzz_tmpdir() { if [ -d /dev/shm ] && [ -w /dev/shm ]; then echo /dev/shm; else echo "${TMPDIR:-/tmp}"; fi; }

fuzz_usage() { echo "usage: $0 fuzz [SECONDS | --runs N] [--export-seeds] [TARGET...]" >&2; exit 2; }

# One target for a time budget: libFuzzer's fork mode on every core.
fuzz_for_seconds() {
  log "fuzzing $target for $seconds s on $jobs processes (ASan + UBSan)"
  (cd "$fuzz/tests/fuzz" && TMPDIR="$(fuzz_tmpdir)" ./gyrofuse_fuzz_$target -fork="$jobs" -max_total_time="$seconds" -timeout=5 \
    -rss_limit_mb=2048 "$corpus" "${inputs[@]}" 2>&1 | tee "$fuzz/fuzz_$target.log" | grep -E '^#|DONE|ERROR|SUMMARY' | tail -n 3)
}

# One target for a number of executions: one job per core, each its share, sharing the corpus.
fuzz_for_runs() {
  local logs="$fuzz/runs_$target" done_runs
  rm -rf "$logs" && mkdir -p "$logs"
  log "fuzzing $target for $runs executions on $jobs processes (ASan + UBSan)"
  (cd "$logs" && TMPDIR="$(fuzz_tmpdir)" "$fuzz/tests/fuzz/gyrofuse_fuzz_$target" -jobs="$jobs" -workers="$jobs" -runs=$(((runs + jobs - 1) / jobs)) \
    -timeout=5 -rss_limit_mb=2048 "$corpus" "${inputs[@]}" >/dev/null 2>&1) || true
  done_runs=$(grep -h '^Done [0-9]* runs' "$logs"/fuzz-*.log | awk '{s += $2} END {print s + 0}')
  log "$target: $done_runs executions; $(grep -h '^#[0-9]' "$logs"/fuzz-*.log | tail -n 1 | grep -oE 'cov: [0-9]+ ft: [0-9]+')"
  if grep -qE 'ERROR|SUMMARY|crash-' "$logs"/fuzz-*.log || [ "$done_runs" -lt "$runs" ]; then
    grep -hE 'ERROR|SUMMARY|crash-' "$logs"/fuzz-*.log >&2 || true
    return 1
  fi
}

# The working corpus replaced by a minimal set with the same coverage over it and the seeds
# (greedy set cover); with --export-seeds, that set without the regressions becomes the seed archive.
fuzz_minimise() {
  local minimal="$fuzz/minimal/$target"
  rm -rf "$minimal" && mkdir -p "$minimal"
  "$fuzz/tests/fuzz/gyrofuse_fuzz_$target" -set_cover_merge=1 "$minimal" "${inputs[@]}" "$corpus" >"$fuzz/merge_$target.log" 2>&1 || return 1
  find "$corpus" -type f -delete && cp "$minimal"/* "$corpus"/
  [ "$export_seeds" = 1 ] || return 0
  local zip="$root/tests/fuzz/seeds/${target}_seed_corpus.zip"
  find "$minimal" -type f -name 'regression-*' -delete
  rm -f "$zip" && (cd "$minimal" && cmake -E tar cf "$zip" --format=zip -- *)
  log "$target: $(ls "$minimal" | wc -l) seeds in ${zip#"$root"/} (commit it)"
}

if [ "$mode" = fuzz ]; then
  shift
  seconds=600 runs= export_seeds=0
  case "${1:-}" in
    --runs) runs="${2:-}"; shift 2 || fuzz_usage; case "$runs" in ''|*[!0-9]*) fuzz_usage ;; esac ;;
    --export-seeds) ;;
    *[!0-9]*) ;;
    ?*) seconds="$1"; shift ;;
  esac
  if [ "${1:-}" = --export-seeds ]; then export_seeds=1; shift; fi
  targets=("$@")
  [ ${#targets[@]} -gt 0 ] || targets=(decoder archive csv euroc truth model simspec turntable spec)
  corpus_root="${GYROFUSE_FUZZ_CORPUS:-/var/cache/gyrofuse/fuzz-corpus}"
  "$root/cmake/deps.sh"
  build_fuzz
  status=0
  for target in "${targets[@]}"; do
    [ -x "$fuzz/tests/fuzz/gyrofuse_fuzz_$target" ] || { echo "no fuzz target '$target'" >&2; exit 2; }
    corpus="$corpus_root/$target"
    inputs=("$fuzz/tests/fuzz/seeds/$target")
    [ -d "$root/tests/fuzz/regressions/$target" ] && inputs+=("$root/tests/fuzz/regressions/$target")
    mkdir -p "$corpus"
    if [ -n "$runs" ]; then fuzz_for_runs || status=1; else fuzz_for_seconds || status=1; fi
    fuzz_minimise || status=1
  done
  log "working corpora: $(du -sh "$corpus_root" | cut -f1) in $corpus_root"
  exit "$status"
fi

"$root/cmake/deps.sh"

if [ -f "$build/CMakeCache.txt" ]; then
  log "build directory $build already configured; re-checking"
fi
mkdir -p "$build"
# The package installs under /usr (the Python module into Debian's lib/python3/dist-packages).
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX=/usr \
  -DGYROFUSE_BUILD_TESTS=ON -DGYROFUSE_BUILD_BENCHMARKS=ON -DGYROFUSE_BUILD_PYTHON=ON >"$build/configure.log" 2>&1 ||
  { cat "$build/configure.log" >&2; exit 1; }

case "$mode" in
  package)
    run_logged "$build/build.log" "build" cmake --build "$build" --target gyrofuse gyrofuse_docs gyrofuse_python -j "$jobs"
    rm -f "$build"/gyrofuse_*_amd64.deb
    run_logged "$build/cpack.log" "cpack" cpack --config "$build/CPackConfig.cmake" -B "$build"
    ls "$build"/gyrofuse_*_amd64.deb
    ;;
  demo)
    run_logged "$build/build.log" "build" cmake --build "$build" --target gyrofuse -j "$jobs"
    unset DISPLAY
    "$build/app/gyrofuse" demo --out "$root/demo-out"
    ;;
  test)
    run_logged "$build/build.log" "build" cmake --build "$build" -j "$jobs"
    build_fuzz
    unset DISPLAY
    status=0
    (cd "$build" && ctest --output-on-failure --timeout 1800 -j "$jobs") || status=$?
    log "fuzzing every parser (ASan + UBSan), ${GYROFUSE_FUZZ_SECONDS:-60} s shared among the targets"
    (cd "$fuzz" && TMPDIR="$(fuzz_tmpdir)" ctest --output-on-failure --timeout 600) || status=$?
    exit "$status"
    ;;
esac
