"""`lipsync live [--input DEVICE] [--block-ms MS] [--vmc HOST:PORT] [--livelink HOST:PORT] [--file WAV] ...`.

Streams live weights to avatar apps: the microphone's causal conversion until Ctrl-C, or a file
played to the output device with its frames on the audio clock (on the wall clock when there is
no output device). One status line a second: level, latency, xruns, frames and packets.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import signal
import sys
import threading
from collections.abc import Iterator

from lipsync_studio.commands.common import add_vtln_option
from lipsync_studio.config import METHODS, SAMPLE_RATE, SHAPE_SETS, ConvertConfig, SolverConfig
from lipsync_studio.io.audio_device.devices import BLOCK_FRAMES
from lipsync_studio.io.live_out import CASINGS, DEFAULT_PORTS, StreamTarget, parse_address


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d, s, t = ConvertConfig(), SolverConfig(), StreamTarget("vmc")
    p = subparsers.add_parser(
        "live",
        help="stream live weights to VSeeFace, VNyan, Unreal ... (VMC over OSC, Live Link Face)",
        description="Convert the microphone (until Ctrl-C) or play a file, and stream the weights "
        f"over UDP. With neither --vmc nor --livelink, streams VMC to 127.0.0.1:{DEFAULT_PORTS['vmc']}.",
    )
    p.add_argument(
        "--vmc",
        action="append",
        nargs="?",
        const="",
        metavar="HOST:PORT",
        help=f"send the VMC protocol (default 127.0.0.1:{DEFAULT_PORTS['vmc']}); may be given twice",
    )
    p.add_argument(
        "--livelink",
        action="append",
        nargs="?",
        const="",
        metavar="HOST:PORT",
        help=f"send Live Link Face packets (default 127.0.0.1:{DEFAULT_PORTS['livelink']})",
    )
    p.add_argument(
        "--input", default=None, metavar="DEVICE", help="input device name or index (default: the system's)"
    )
    p.add_argument(
        "--block-ms",
        type=float,
        default=None,
        metavar="MS",
        help=f"microphone: input block in ms (default {1000 * BLOCK_FRAMES // SAMPLE_RATE}); shorter is "
        "sooner, longer is safer on a busy machine",
    )
    p.add_argument("--file", default=None, metavar="AUDIO", help="stream this file instead of the microphone")
    p.add_argument(
        "--output",
        default=None,
        metavar="DEVICE",
        help="with --file: output device name or index, or 'none' to stream on the wall clock without sound",
    )
    p.add_argument("--method", choices=METHODS, default=d.method, help="trajectory only with --file")
    add_vtln_option(p)
    p.add_argument(
        "--history", type=int, default=None, help="L of the proposed method (default: the model's)"
    )
    p.add_argument("--shapes", choices=SHAPE_SETS, default=s.shapes, help="blendshapes the solve may use")
    p.add_argument(
        "--casing", choices=CASINGS, default=t.casing, help="VMC names: jawOpen, JawOpen or jawopen"
    )
    p.add_argument(
        "--vrm", action="store_true", help="VMC: send VRM presets A/I/U/E/O/Blink instead of ARKit names"
    )
    p.add_argument("--unbundled", action="store_true", help="VMC: separate messages, not one bundle a frame")
    p.add_argument("--subject", default=t.subject, help="Live Link subject name")
    p.add_argument("--fps", type=float, default=t.fps, help="Live Link frame rate of the frame times")
    p.add_argument("--seconds", type=float, default=None, help="stop after streaming this many seconds")
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument(
        "--voice",
        default=None,
        metavar="VOICE.npz",
        help="a voice calibration from `lipsync adapt` for this model",
    )
    p.add_argument("--head", default=None, help="head: default, ict, or a head file/folder")
    p.set_defaults(run=run)


def targets_of(args: argparse.Namespace) -> list[StreamTarget]:
    """The receivers the flags name (VMC on localhost when none is named)."""
    vmc, livelink = args.vmc or [], args.livelink or []
    if not vmc and not livelink:
        vmc = [""]
    out = []
    for protocol, addresses in (("vmc", vmc), ("livelink", livelink)):
        for text in addresses:
            host, port = parse_address(text, protocol=protocol) if text else ("127.0.0.1", None)
            out.append(
                StreamTarget(
                    protocol,
                    host=host,
                    port=port,
                    casing=args.casing,
                    vrm_presets=args.vrm,
                    bundled=not args.unbundled,
                    subject=args.subject,
                    fps=args.fps,
                )
            )
    return out


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.errors import ParameterError
    from lipsync_studio.io.live_out.target import resolve
    from lipsync_studio.io.voice_file import describe_voice
    from lipsync_studio.pipeline import Pipeline
    from lipsync_studio.pipeline.live import (
        FileStream,
        LiveStatus,
        MicrophoneStream,
        block_frames,
        default_block_ms,
        open_senders,
    )

    targets = targets_of(args)
    for target in targets:
        resolve(target)  # a bad host fails before the model loads
    if args.method == "trajectory" and args.file is None:
        raise ParameterError("the trajectory method needs the whole clip; use --file, or --method proposed")
    if args.seconds is not None and args.seconds <= 0:
        raise ParameterError(f"--seconds must be positive, got {args.seconds:g}")
    blocksize = block_frames(args.block_ms if args.block_ms is not None else default_block_ms())
    config = ConvertConfig(
        method=args.method, history=args.history, vtln=args.vtln, solver=SolverConfig(shapes=args.shapes)
    )
    pipeline = Pipeline.load(args.model, args.head, voice=args.voice)
    senders = open_senders(targets, channel_names=pipeline.names)
    stop = threading.Event()

    def show(status: LiveStatus) -> None:
        print(status.line(), flush=True)

    try:
        stream: FileStream | MicrophoneStream
        if args.file is not None:
            output = False if (args.output or "").lower() == "none" else _device(args.output)
            stream = FileStream(pipeline, senders, args.file, config=config, output_device=output)
        else:
            stream = MicrophoneStream(
                pipeline, senders, config=config, device=_device(args.input), blocksize=blocksize
            )
        heard = describe_voice(pipeline.voice, vtln=config.vtln)
        if args.voice:
            heard = f"with the calibration {args.voice}, {heard}"
        print(
            f"streaming {stream.source} to {', '.join(t.text for t in targets)} ({heard}); Ctrl-C stops",
            file=sys.stderr,
            flush=True,
        )
        try:
            with _ctrl_c_sets(stop):
                final = stream.run(stop=stop, on_status=show, seconds=args.seconds)
        except KeyboardInterrupt:
            final = stream.status()
    finally:
        for sender in senders:
            sender.close()
    # Closing sent what was still queued: count it.
    done = dataclasses.replace(
        final,
        frames_sent=sum(s.frames_sent for s in senders),
        frames_dropped=sum(s.frames_dropped for s in senders),
        packets_sent=sum(s.packets_sent for s in senders),
    )
    print(f"done ({stream.clock} clock): {done.line()}", flush=True)
    return 0


@contextlib.contextmanager
def _ctrl_c_sets(stop: threading.Event) -> Iterator[None]:
    """Ctrl-C sets ``stop``, so the stream ends between two blocks and closes its recorder and
    senders in order (an interrupt raised wherever the main thread happened to be could land in
    the recorder's own stopping and leave it open); a second Ctrl-C interrupts at once."""

    def stop_or_interrupt(signum: int, frame: object) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, stop_or_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _device(text: str | None) -> str | int | None:
    if text is None or text == "":
        return None
    return int(text) if text.isdigit() else text
