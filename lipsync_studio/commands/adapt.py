"""`lipsync adapt SPEECH... -o VOICE.npz [--model M]`: calibrate a model to a voice from its speech."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from lipsync_studio.core.adapt import RELEVANCE

    p = subparsers.add_parser(
        "adapt",
        help="calibrate the model to a voice from recordings of it (no video needed)",
        description="MAP-adapt the audio side of the model's GMMs to one voice's unlabelled speech; "
        "then `lipsync convert --voice VOICE.npz` converts that voice with it.",
    )
    p.add_argument(
        "speech", nargs="+", help="recordings of the voice (audio files or folders)"
    )
    p.add_argument("-o", "--output", required=True, help="voice calibration to write (.npz)")
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument(
        "--relevance",
        type=float,
        default=RELEVANCE,
        help=f"MAP relevance tau: frames weighing as much as the trained mean (default {RELEVANCE:g})",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.commands.convert import expand_inputs
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.io.voice_file import save_voice
    from lipsync_studio.pipeline import Pipeline

    pipeline = Pipeline.load(args.model)
    rate = pipeline.model.feature_config.sample_rate
    audio = [load_audio(path, rate) for path in expand_inputs(args.speech)]
    adapted = pipeline.calibrate(audio, relevance=args.relevance)
    path = save_voice(Path(args.output), adapted, base=pipeline.model)
    seconds = adapted.meta["voice"]["seconds"]
    print(
        f"wrote {path}: a voice calibration from {seconds:.1f} s of speech in {len(audio)} file(s)",
        file=sys.stderr,
    )
    return 0
