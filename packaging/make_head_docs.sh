#!/usr/bin/env bash
# Remake every picture of the heads in docs/ (run after the default head or the renderer changes):
#   - contact sheets and front / three-quarter stills of the default head and of ICT-FaceKit;
#   - the compare strip (GRID s1 bbaf2n, conventional | proposed | truth at 0.4 s steps);
#   - docs/demo_default_vs_ict.mp4: the first 5 s of the bundled demo audio, default head left,
#     ICT-FaceKit right;
#   - the README screenshot (bbaf5a in Compare mode at 1.25 s, under Xvfb).
# Usage, from the checkout with its venv: bash packaging/make_head_docs.sh   (about 5 minutes)
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-.venv/bin/python}
export LIPSYNC_DATA=${LIPSYNC_DATA:-$(cd .. && pwd)/shared/data}
utts="$LIPSYNC_DATA/grid_s1/utts"
if [ ! -d "$utts" ]; then
    echo "make_head_docs: no GRID utterances in $utts; set LIPSYNC_DATA to the shared data folder" >&2
    exit 2
fi

"$py" -m lipsync_studio.bench.gallery default docs --compare "$utts/bbaf2n.wav" --frames 12,24,36,48,60
"$py" -m lipsync_studio.bench.gallery ict docs

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
ffmpeg=$("$py" -c "import imageio_ffmpeg; print(imageio_ffmpeg.get_ffmpeg_exe())")
"$ffmpeg" -loglevel error -y -i assets/audio/demo.wav -t 5 "$work/demo5.wav"
for head in default ict; do
    "$py" -m lipsync_studio.cli render "$work/demo5.wav" --head "$head" --size 640x480 -o "$work/$head.mp4"
done
"$ffmpeg" -loglevel error -y -i "$work/default.mp4" -i "$work/ict.mp4" \
    -filter_complex "[0:v][1:v]hstack=inputs=2[v]" -map "[v]" -map 0:a \
    -c:v libx264 -crf 20 -pix_fmt yuv420p -c:a aac -shortest docs/demo_default_vs_ict.mp4

xvfb-run -a -s "-screen 0 1920x1080x24" "$py" -m lipsync_studio.ui.app "$utts/bbaf5a.wav" \
    --compare --at 1.25 --size 1600x1000 --screenshot docs/screenshot.png --quit-after 30
echo "make_head_docs: docs/ remade"
