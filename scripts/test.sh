#!/usr/bin/env bash
# Set everything up (scripts/setup.sh), then run the whole test suite (which includes ruff).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
exec .venv/bin/python -m pytest -q tests "$@"
