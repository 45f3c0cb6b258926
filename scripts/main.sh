#!/usr/bin/env bash
# Set everything up (scripts/setup.sh), then run the rig's main job (`sma-rig main`).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
exec .venv/bin/sma-rig main "$@"
