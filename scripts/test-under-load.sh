#!/usr/bin/env bash
# The whole suite N times in a row (default 5) with the cores oversubscribed: one busy loop per
# core beside it (issue 12). Stops at the first failing run; prints each run's summary line.
# Usage: bash scripts/test-under-load.sh [N] [pytest options...]
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-5}"
shift || true
bash scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
export PYTHONFAULTHANDLER=1  # every test process: all threads' stacks on a fatal signal
busy=()
for _ in $(seq "$(nproc)"); do
  python3 -c "while True: pass" &
  busy+=("$!")
done
trap 'kill "${busy[@]}" 2>/dev/null || true' EXIT
for k in $(seq "$runs"); do
  began=$(date +%s)
  if ! .venv/bin/python -m pytest -q -rf -n auto --dist worksteal tests "$@" > "/tmp/sma_under_load_$k.log" 2>&1; then
    tail -5 "/tmp/sma_under_load_$k.log"
    echo "run $k of $runs FAILED after $(( $(date +%s) - began )) s (log: /tmp/sma_under_load_$k.log)"
    exit 1
  fi
  echo "run $k of $runs: $(tail -1 "/tmp/sma_under_load_$k.log") ($(( $(date +%s) - began )) s, load $(cut -d' ' -f1 /proc/loadavg))"
done
