"""The app's side of ``lipsync bench --live``: record from the input device with the real window
and log when each live frame of the head is painted and presented.

Run as ``python -m lipsync_studio.bench.live_probe --seconds S [--model M] [--wav W] [--block-ms B]``
(``bench.live`` starts it in a child process with a display of its own). Once the window records
it prints ``recording``; after ``S`` seconds it prints one JSON object with, for every paint of the
live head, ``time.monotonic`` at the end of ``paintGL`` and the jawOpen weight drawn, when each
paint began (the window's update request), and the times of the buffer swaps that presented them
(``frameSwapped``); and, with their jawOpen, when the live worker made each frame (with the
frames converted so far and the block's compute time) and when the GUI thread received it.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def measure(
    model: str | None, seconds: float, *, wav: str | None = None, block_ms: int | None = None
) -> dict[str, Any]:
    """Record for ``seconds`` (to ``wav``, kept, or a temporary file), with the Block control
    at ``block_ms`` (the default when None), and log the paints; see the module docstring."""
    from PySide6.QtCore import Qt

    from lipsync_studio.bench.stall_probe import delete_now, probe_window, run_until
    from lipsync_studio.ui.app import application

    app = application()
    paint_times: list[float] = []
    paint_jaw: list[float] = []
    presented: list[float] = []
    paint_started: list[float] = []
    made: list[tuple[float, float, float, float]] = []
    arrived: list[tuple[float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        window = probe_window(model, Path(tmp))
        window.show()
        state, recording, errors = window.state, window.recording, window.feedback.errors
        run_until(app, lambda: state.pipeline is not None and window.worker.warm_ups_done > 0, 120)
        if state.pipeline is None:
            raise SystemExit("the model did not load: " + "; ".join(errors[-2:]))
        names = state.pipeline.names
        jaw = names.index("jawOpen") if "jawOpen" in names else 0
        surface = window.head_view.surface

        def painted() -> None:
            weights = surface.weights
            if recording.recorder is not None and weights:
                paint_times.append(time.monotonic())
                paint_jaw.append(float(weights[0][jaw]))

        surface.frameDrawn.connect(painted)
        surface.frameSwapped.connect(lambda: presented.append(time.monotonic()))
        paint_filter = _paint_starts(paint_started)
        surface.installEventFilter(paint_filter)
        state.set_input_device("pulse")
        if block_ms is not None:
            block = window.controls.recording.block_size
            if block.findData(block_ms) < 0:
                raise SystemExit(f"the Block control has no {block_ms} ms")
            block.setCurrentIndex(block.findData(block_ms))
        # After the window's own slot: the frame has been handed to the head view.
        state.liveFrame.connect(lambda w: arrived.append((time.monotonic(), float(w[jaw]))))
        worker = recording.live_worker if recording.start(wav or Path(tmp) / "probe.wav") else None
        if worker is None:
            raise SystemExit("recording did not start: " + "; ".join(errors[-2:]))
        blocksize = worker.recorder.blocksize
        # On the live worker's thread, as each frame is made.
        worker.frames.connect(
            lambda w, ms: made.append((time.monotonic(), float(w[jaw]), float(worker.frames_converted), ms)),
            Qt.ConnectionType.DirectConnection,
        )
        print("recording", flush=True)
        run_until(app, lambda: False, seconds)
        recording.stop()
        xruns = recording.last_recording.xruns if recording.last_recording else None
        surface.removeEventFilter(paint_filter)
        fc = state.pipeline.model.feature_config
        window.close()
        delete_now(app, window)
    return {
        "paint_times": paint_times,
        "paint_started": paint_started,
        "paint_jaw": paint_jaw,
        "presented_times": presented,
        "made": made,
        "arrived": arrived,
        "paints": len(paint_times),
        "input_xruns": xruns,
        "blocksize": blocksize,
        "hop_length": fc.hop_length,
        "win_length": fc.win_length,
        "sample_rate": fc.sample_rate,
    }


def _paint_starts(times: list[float]) -> Any:
    """An event filter logging ``time.monotonic`` at each update request of a GL window: the
    start of the paint (``paintGL`` and the swap run inside that event)."""
    from PySide6.QtCore import QEvent, QObject

    class PaintStarts(QObject):
        def eventFilter(self, _watched: QObject, event: QEvent) -> bool:
            if event.type() == QEvent.Type.UpdateRequest:
                times.append(time.monotonic())
            return False

    return PaintStarts()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lipsync_studio.bench.live_probe")
    p.add_argument("--model")
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--wav", help="keep the recording here")
    p.add_argument("--block-ms", type=int)
    args = p.parse_args(argv)
    print(json.dumps(measure(args.model, args.seconds, wav=args.wav, block_ms=args.block_ms)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
