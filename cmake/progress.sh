# Sourced by deps.sh and run.sh: a long step's output goes to a log file, the terminal shows one
# progress line (rewritten in place on a terminal, a line a minute in a pipe such as CI), and a
# failure prints the log's last lines and its path.
#   run_logged LOG "what" command args...
run_logged() {
  local logfile=$1 what=$2
  shift 2
  mkdir -p "$(dirname "$logfile")"
  local start=$SECONDS last=0
  "$@" >"$logfile" 2>&1 &
  local pid=$!
  while kill -0 "$pid" 2>/dev/null; do
    sleep 2
    local elapsed=$((SECONDS - start)) step
    step=$(tail -n 5 "$logfile" 2>/dev/null | grep -o '^\[[0-9]*/[0-9]*\]' | tail -n 1 || true)
    if [ -t 1 ]; then
      printf '\r[gyrofuse] %s %s %d min %02d s ' "$what" "$step" $((elapsed / 60)) $((elapsed % 60))
    elif [ $((elapsed - last)) -ge 60 ]; then
      printf '[gyrofuse] %s %s %d min\n' "$what" "$step" $((elapsed / 60))
      last=$elapsed
    fi
  done
  local status=0
  wait "$pid" || status=$?
  if [ -t 1 ]; then printf '\n'; fi
  if [ "$status" -ne 0 ]; then
    printf '[gyrofuse] %s failed (exit %d); the last lines of %s:\n' "$what" "$status" "$logfile" >&2
    tail -n 40 "$logfile" >&2
    return "$status"
  fi
  printf '[gyrofuse] %s: done in %d min %02d s (log: %s)\n' "$what" $(((SECONDS - start) / 60)) $(((SECONDS - start) % 60)) "$logfile"
}
