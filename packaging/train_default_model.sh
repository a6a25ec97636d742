#!/usr/bin/env bash
# Train the bundled default model (reads $LIPSYNC_DATA, default ../shared/data).
# Two speakers: GRID s1, the model's own face, neutral and voice, and GRID s4, each speaker's
# motion taken about their own face and s4 heard through the vocal-tract warp nearest s1's
# (chosen by likelihood). The default front end (running CMVN; each frame stacked with its 4
# past frames and reduced to 20 features by PCA, no look-ahead), two multi-condition copies of
# every s1 utterance and ten of every s4 one (random voice, room, band, noise or other voices,
# line codec, level and 8-12 bit storage: core/augment.py), EM on every 8th frame, M = 16,
# Ma = 40, L = 11, principal GMMs for every shipped L. One s1 utterance in ten is held out, and
# the ten s4 clips of packaging/grid_s4_held_out.txt; the model lists them for evaluation.
#   bash packaging/train_default_model.sh [MIXTURES] [OUTPUT]
#   SPEAKERS=grid_s1 bash packaging/train_default_model.sh 16 OUT   the s1-only model
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
DATA=${LIPSYNC_DATA:-$HERE/../shared/data}
MIXTURES=${1:-16}
OUTPUT=${2:-$HERE/assets/models/default.npz}
SPEAKERS=${SPEAKERS:-grid_s1 grid_s4}
CORPORA=()
for s in $SPEAKERS; do CORPORA+=("$DATA/$s/utts"); done
"$HERE/.venv/bin/lipsync" train "${CORPORA[@]}" -o "$OUTPUT" \
  --mixtures "$MIXTURES" --aux-mixtures 40 --history 11 --histories 1,3,5,7,11,15,21,31 \
  --context-past 4 --context-ahead 0 --context-dims 20 \
  --hold-out 0.1 --keep-out "$HERE/packaging/grid_s4_held_out.txt" --seed 0 --augment 2 \
  --speaker-copies 10 --speaker-warps auto --em-subsample 8 --max-iter 100 --jobs 2
