#!/usr/bin/env bash
# The README's test command: set up what is missing (scripts/setup_env.sh), then run the
# whole suite (unit tests of every package and the system tests in tests/).
#   scripts/test.sh [pytest arguments]      (WAAM_TEST_WORKERS=0: no parallel workers)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup_env.sh
# shellcheck disable=SC1091
source scripts/env.sh
# Test files run side by side in pytest-xdist workers, each file whole on one worker (its
# module fixtures, a graph among them, start once); every run takes ROS domains of its own
# (conftest.py). WAAM_TEST_WORKERS: how many (default: the CPUs, at most 4; 0: one process).
WORKERS="${WAAM_TEST_WORKERS:-$(python -c 'import os; print(min(len(os.sched_getaffinity(0)), 4))')}"
if [ "$WORKERS" -gt 0 ]; then
  set -- -n "$WORKERS" --dist loadfile "$@"
fi
exec python -m pytest "$@"
