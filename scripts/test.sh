#!/usr/bin/env bash
# Set everything up (scripts/setup.sh), then run the whole test suite (which includes ruff).
# --quick: the quick tier to run while working (tests marked quick: the core, a graph run, a
# bag, a foreign controller). Other arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
export PYTHONFAULTHANDLER=1  # every test process: all threads' stacks on a fatal signal
tier=()
if [ "${1:-}" = "--quick" ]; then
  shift
  tier=(-m quick)
fi
# every core runs tests (pytest-xdist: each worker starts on its own part of the suite and
# takes over tests from another when it runs out: worksteal), each with its own ROS domains
exec .venv/bin/python -m pytest -q -n auto --dist worksteal tests "${tier[@]}" "$@"
