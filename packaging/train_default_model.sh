#!/usr/bin/env bash
# Train the bundled default model on GRID s1 (reads $LIPSYNC_DATA, default ../shared/data).
# The default front end (running CMVN; each frame stacked with its 4 past frames and reduced to
# 20 features by PCA, no look-ahead), two multi-condition copies of every training utterance
# (random voice, room, band, noise or other voices, line codec, level and 8-12 bit storage:
# core/augment.py), EM on every 8th frame of the three, M = 16, Ma = 40, L = 11, principal GMMs
# for every shipped L, and one utterance in ten held out (listed in the model) for evaluation on
# unseen speech.
#   bash packaging/train_default_model.sh [MIXTURES] [OUTPUT]
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
DATA=${LIPSYNC_DATA:-$HERE/../shared/data}
MIXTURES=${1:-16}
OUTPUT=${2:-$HERE/assets/models/grid_s1_default.npz}
"$HERE/.venv/bin/lipsync" train "$DATA/grid_s1/utts" -o "$OUTPUT" \
  --mixtures "$MIXTURES" --aux-mixtures 40 --history 11 --histories 1,3,5,7,11,15,21,31 \
  --context-past 4 --context-ahead 0 --context-dims 20 \
  --hold-out 0.1 --seed 0 --augment 2 --em-subsample 8 --max-iter 100 --jobs 2
