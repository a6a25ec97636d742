"""`lipsync adapt SPEECH... -o VOICE.npz` or `lipsync adapt --video VIDEO_OR_FOLDER... -o VOICE.npz`:
calibrate a model to a speaker, from recordings of their voice or from video of them speaking."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from lipsync_studio.pipeline.tracking import TrackSummary


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from lipsync_studio.core.adapt import REGRESSION_RELEVANCE, RELEVANCE

    p = subparsers.add_parser(
        "adapt",
        help="calibrate the model to a speaker: from recordings of the voice, or from video (voice and face)",
        description="From recordings (no video needed): choose the voice's vocal-tract-length warp and fit "
        "the audio side of every GMM to it. From video (--video, about 1-5 minutes): track the face, then "
        "adapt the audio and visual sides of every GMM to the speaker, on the speaker's own face. Then "
        "`lipsync convert --voice VOICE.npz` (and batch, live, the app) use the calibration.",
    )
    p.add_argument("speech", nargs="*", help="recordings of the voice (audio files or folders)")
    p.add_argument(
        "--video",
        nargs="+",
        type=Path,
        default=None,
        metavar="VIDEO_OR_FOLDER",
        help="videos of the speaker, folders of them, or a corpus folder tracked by `lipsync track`",
    )
    p.add_argument("-o", "--output", required=True, help="voice calibration to write (.npz)")
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument(
        "--tracked",
        type=Path,
        default=None,
        help="with --video: where the videos are tracked to (default: the user cache)",
    )
    p.add_argument("--jobs", type=int, default=2, help="with --video: videos tracked at once")
    p.add_argument(
        "--relevance",
        type=float,
        default=None,
        help=f"MAP relevance: of the audio means (default {RELEVANCE:g} frames), or with --video of each "
        f"mixture's regression in the principal GMMs (default {REGRESSION_RELEVANCE:g}; the conventional "
        "GMM's is half of it, the trajectory GMM's a quarter)",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.commands.common import stage_bars
    from lipsync_studio.commands.convert import expand_inputs
    from lipsync_studio.commands.track import command_tracker
    from lipsync_studio.core.adapt import REGRESSION_RELEVANCE, RELEVANCE
    from lipsync_studio.errors import ParameterError
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.io.voice_file import save_voice
    from lipsync_studio.pipeline import Pipeline
    from lipsync_studio.pipeline.adapt_speaker import adapt_from_videos

    if bool(args.speech) == bool(args.video):
        raise ParameterError("give recordings of the voice, or --video VIDEO_OR_FOLDER..., not both")
    pipeline = Pipeline.load(args.model)
    model = pipeline.model
    if args.video:
        tracker = command_tracker(jobs=args.jobs, command="adapt")

        def track(videos: list[Path], out: Path) -> list[TrackSummary]:
            print(f"lipsync adapt: tracking {len(videos)} video(s) into {out}", file=sys.stderr)
            return tracker(videos, out)

        with stage_bars({"reading corpus": "utt", "adapting": "step"}) as progress:
            adapted = adapt_from_videos(
                model,
                list(args.video),
                cache=args.tracked,
                track=track,
                speaker=Path(args.output).stem,
                relevance=REGRESSION_RELEVANCE if args.relevance is None else args.relevance,
                progress=progress,
            )
        what = f"the voice and face of {adapted.meta['voice']['utterances']} utterance(s)"
    else:
        rate = model.feature_config.sample_rate
        audio = [load_audio(path, rate) for path in expand_inputs(args.speech)]
        adapted = pipeline.calibrate(audio, relevance=RELEVANCE if args.relevance is None else args.relevance)
        what = f"a voice calibration from {len(audio)} file(s)"
    path = save_voice(Path(args.output), adapted, base=model)
    voice = adapted.meta["voice"]
    print(
        f"wrote {path}: {what}, {voice['seconds']:.1f} s of speech (vocal-tract warp {voice['warp']:.2f})",
        file=sys.stderr,
    )
    return 0
