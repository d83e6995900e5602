#!/usr/bin/env bash
# Reproduce the shipped default models (waam_model/models/rnn16.* and loglog.json): the
# default data campaign of 12-layer walls on the in-process plant (21 walls, one CSV), then
# a size-16 simple RNN on the paper's inputs trained for 5000 epochs and the log-log model
# fitted on the same training split. About 8 minutes on 2 cores.
#   scripts/train_default_models.sh [RUN_DIR]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUN="${1:-runs/default-models}"
bash scripts/setup_env.sh
# shellcheck disable=SC1091
source scripts/env.sh
waam campaign --in-process --layers 12 --seed 0 --out "$RUN/campaign" --json "$RUN/campaign.json"
waam train "$RUN/campaign/campaign.csv" --out "$RUN/train" --structure rnn --size 16 \
  --epochs 5000 --model-inputs paper --patience 0 --seed 0 --split-by layer --threads 2 \
  --json "$RUN/train.json"
cp "$RUN/train/rnn16.pt" "$RUN/train/rnn16.json" "$RUN/train/loglog.json" waam_model/models/
echo "shipped models updated from $RUN (commit waam_model/models/)"
