#!/usr/bin/env bash
# The README's test command: set up what is missing (scripts/setup_env.sh), then run the
# whole suite (unit tests of every package and the system tests in tests/).
#   scripts/test.sh [pytest arguments]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup_env.sh
# shellcheck disable=SC1091
source scripts/env.sh
exec python -m pytest "$@"
