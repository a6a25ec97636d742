#!/usr/bin/env bash
# The 5-fold cross-validation sweep of docs/crossval/ (resumable: rerun to continue a cut-off run).
#   bash packaging/run_crossval.sh [OUT_DIR]
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
DATA=${LIPSYNC_DATA:-$HERE/../shared/data}
OUT=${1:-$HERE/build/crossval}
"$HERE/.venv/bin/lipsync" crossval "$DATA/grid_s1/utts" --mixtures 1,2,4,8,16,32,64,128 \
  --aux-mixtures 40,80 --folds 5 --history 11 --em-subsample 8 --max-iter 25 --jobs 2 -o "$OUT"
mkdir -p "$HERE/docs/crossval"
cp "$OUT/crossval.json" "$OUT/crossval.csv" "$OUT/crossval.png" "$HERE/docs/crossval/"
