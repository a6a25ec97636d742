#!/usr/bin/env bash
# Train the bundled default model on GRID s1 (reads $LIPSYNC_DATA, default ../shared/data).
# The default front end (running CMVN; each frame stacked with its 4 past frames and reduced to
# 20 features by PCA, no look-ahead), two multi-condition copies of every training utterance
# (random voice, room, band, noise or other voices, line codec, level and 8-12 bit storage:
# core/augment.py), EM on every 8th frame of the three, M = 16, Ma = 40, L = 11, principal GMMs
# for every shipped L, and one utterance in ten held out (listed in the model) for evaluation on
# unseen speech.
#   bash packaging/train_default_model.sh [MIXTURES] [OUTPUT]
# With SPEAKERS="grid_s1 grid_s4" it trains the two-speaker model the README weighs against the
# bundled one: GRID s4's shared clips join, each speaker's motion about their own face, s4 heard
# through the vocal-tract warp nearest s1's and given ten multi-condition copies of each clip;
# the ten s4 clips of packaging/grid_s4_held_out.txt are kept out (and listed) for evaluation.
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
DATA=${LIPSYNC_DATA:-$HERE/../shared/data}
MIXTURES=${1:-16}
OUTPUT=${2:-$HERE/assets/models/grid_s1_default.npz}
SPEAKERS=${SPEAKERS:-grid_s1}
CORPORA=()
for s in $SPEAKERS; do CORPORA+=("$DATA/$s/utts"); done
MORE=()
if [ ${#CORPORA[@]} -gt 1 ]; then
  MORE=(--keep-out "$HERE/packaging/grid_s4_held_out.txt" --speaker-copies 10 --speaker-warps auto)
fi
"$HERE/.venv/bin/lipsync" train "${CORPORA[@]}" -o "$OUTPUT" \
  --mixtures "$MIXTURES" --aux-mixtures 40 --history 11 --histories 1,3,5,7,11,15,21,31 \
  --context-past 4 --context-ahead 0 --context-dims 20 \
  --hold-out 0.1 --seed 0 --augment 2 --em-subsample 8 --max-iter 100 --jobs 2 "${MORE[@]}"
