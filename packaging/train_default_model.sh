#!/usr/bin/env bash
# Train the bundled default model on GRID s1 (reads $LIPSYNC_DATA, default ../shared/data).
# Ma = 40, L = 11, M from the cross-validation (docs/crossval/), principal GMMs for every shipped L,
# one utterance in ten held out (listed in the model) for evaluation on unseen speech.
#   bash packaging/train_default_model.sh [MIXTURES]
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
DATA=${LIPSYNC_DATA:-$HERE/../shared/data}
MIXTURES=${1:-16}
"$HERE/.venv/bin/lipsync" train "$DATA/grid_s1/utts" -o "$HERE/assets/models/grid_s1_default.npz" \
  --mixtures "$MIXTURES" --aux-mixtures 40 --history 11 --histories 1,3,5,7,11,15,21,31 \
  --hold-out 0.1 --seed 0 --em-subsample 4 --max-iter 100 --jobs 2
