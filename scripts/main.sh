#!/usr/bin/env bash
# The README's main job: set up what is missing, then run a simulated closed-loop build
# through the node graph and print its per-layer table.
#   scripts/main.sh [waam build arguments]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup_env.sh
# shellcheck disable=SC1091
source scripts/env.sh
exec waam build --layers 6 --dwell 45 "$@"
