#!/usr/bin/env bash
# The 5-fold cross-validation sweeps of docs/crossval/ (resumable: rerun to continue a cut-off run).
#   bash packaging/run_crossval.sh [paper|default] [OUT_DIR]
# paper: the paper's absolute MFCCs (Fig. 5), M = 1..128, Ma = 40 and 80, into docs/crossval/.
# default: the default front end (running CMVN, 4 past frames to 20 features), M = 1, 4, 16, 32,
# Ma = 40, into docs/crossval/default/. Neither uses multi-condition copies: this compares front
# ends on clean speech.
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
DATA=${LIPSYNC_DATA:-$HERE/../shared/data}
FRONT_END=${1:-paper}
case "$FRONT_END" in
  paper) MIXTURES=1,2,4,8,16,32,64,128; AUX=40,80; DOCS=$HERE/docs/crossval ;;
  default) MIXTURES=1,4,16,32; AUX=40; DOCS=$HERE/docs/crossval/default ;;
  *) echo "usage: run_crossval.sh [paper|default] [OUT_DIR]" >&2; exit 2 ;;
esac
OUT=${2:-$HERE/build/crossval_$FRONT_END}
"$HERE/.venv/bin/lipsync" crossval "$DATA/grid_s1/utts" --front-end "$FRONT_END" --mixtures "$MIXTURES" \
  --aux-mixtures "$AUX" --folds 5 --history 11 --em-subsample 8 --max-iter 25 --jobs 2 -o "$OUT"
mkdir -p "$DOCS"
cp "$OUT/crossval.json" "$OUT/crossval.csv" "$OUT/crossval.png" "$DOCS/"
