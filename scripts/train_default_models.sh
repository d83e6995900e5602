#!/usr/bin/env bash
# Reproduce the shipped default models (waam_model/models/rnn16.* and loglog.json):
# the default data campaign on the simulated cell through the node graph (21 walls, one
# bag each), then a size-16 simple RNN trained for 5000 epochs and the log-log model fitted
# on the same training split. Takes about half an hour on 2 cores.
#   scripts/train_default_models.sh [RUN_DIR]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUN="${1:-runs/default-models}"
bash scripts/setup_env.sh
# shellcheck disable=SC1091
source scripts/env.sh
waam campaign --layers 3 --seed 0 --out "$RUN/campaign" --json "$RUN/campaign.json"
waam train "$RUN/campaign/bags" --out "$RUN/train" --structure rnn --size 16 --epochs 5000 \
  --seed 0 --split-by layer --json "$RUN/train.json"
cp "$RUN/train/rnn16.pt" "$RUN/train/rnn16.json" "$RUN/train/loglog.json" waam_model/models/
echo "shipped models updated from $RUN (commit waam_model/models/)"
