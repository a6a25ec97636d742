#!/usr/bin/env bash
# The learning curve on GRID s1 (reads $LIPSYNC_DATA, default ../shared/data): train on 25, 50,
# 100, 200, 400 and 810 utterances and evaluate proposed and conventional on the same 91 held-out
# utterances as the bundled model. The bundled settings (M = 32, Ma = 40, L = 11, EM on every 8th
# frame, at most 100 iterations, seed 0) without the multi-condition copies, which would triple
# the time; only L = 11 is trained.
#   bash packaging/learning_curve.sh [OUTPUT_DIR]
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
DATA=${LIPSYNC_DATA:-$HERE/../shared/data}
OUTPUT=${1:-$HERE/docs/learning_curve_run}
"$HERE/.venv/bin/python" "$HERE/packaging/learning_curve.py" "$DATA/grid_s1/utts" -o "$OUTPUT" \
  --sizes 25,50,100,200,400,810 --mixtures 32 --aux-mixtures 40 --history 11 \
  --em-subsample 8 --max-iter 100 --methods proposed,conventional --seed 0 --jobs 2
