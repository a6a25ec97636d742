"""The app's side of ``lipsync bench --live``: record from the input device with the real window
and log when each live frame of the head is painted and presented.

Run as ``python -m lipsync_studio.ui.live_probe --seconds S [--model M]``
(``lipsync_studio.commands.live_bench`` starts it, since the CLI never imports the UI). Once the
window records it prints ``recording``; after ``S`` seconds it prints one JSON object with, for
every paint of the live head, ``time.monotonic`` at the end of ``paintGL`` and the jawOpen weight
drawn, and the times of the buffer swaps that presented them (``frameSwapped``); and, with
their jawOpen, when the live worker made each frame and when the GUI thread received it.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def measure(model: str | None, seconds: float) -> dict[str, Any]:
    from PySide6.QtCore import QSettings, Qt
    from PySide6.QtGui import QSurfaceFormat
    from PySide6.QtWidgets import QApplication

    from lipsync_studio.ui.head_view import default_surface_format
    from lipsync_studio.ui.main_window import MainWindow
    from lipsync_studio.ui.stall_probe import _delete, _wait

    QSurfaceFormat.setDefaultFormat(default_surface_format())
    app = QApplication.instance() or QApplication(sys.argv[:1])
    paint_times: list[float] = []
    paint_jaw: list[float] = []
    presented: list[float] = []
    made: list[tuple[float, float]] = []
    arrived: list[tuple[float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        settings = QSettings(str(Path(tmp) / "probe.ini"), QSettings.Format.IniFormat)
        window = MainWindow(
            model=model, settings=settings, retrain_options={"cache_dir": Path(tmp) / "cache"}
        )
        window.resize(1400, 900)
        window.show()
        _wait(app, lambda: window.pipeline is not None and window.worker.warm_ups_done > 0, 120)
        if window.pipeline is None:
            raise SystemExit("the model did not load: " + "; ".join(window.errors[-2:]))
        names = window.pipeline.names
        jaw = names.index("jawOpen") if "jawOpen" in names else 0
        surface = window.head_view.surface

        def painted() -> None:
            weights = surface.weights
            if window.recorder is not None and weights:
                paint_times.append(time.monotonic())
                paint_jaw.append(float(weights[0][jaw]))

        surface.frameDrawn.connect(painted)
        surface.frameSwapped.connect(lambda: presented.append(time.monotonic()))
        window.state.input_device = "pulse"
        # After the window's own slot: the frame has been handed to the head view.
        window.state.liveFrame.connect(lambda w: arrived.append((time.monotonic(), float(w[jaw]))))
        worker = window.live_worker if window.start_recording(Path(tmp) / "probe.wav") else None
        if worker is None:
            raise SystemExit("recording did not start: " + "; ".join(window.errors[-2:]))
        # On the live worker's thread, as each frame is made.
        worker.frames.connect(
            lambda w, _ms: made.append((time.monotonic(), float(w[jaw]))), Qt.ConnectionType.DirectConnection
        )
        print("recording", flush=True)
        _wait(app, lambda: False, seconds)
        window.stop_recording()
        xruns = window.last_recording.xruns if window.last_recording else None
        window.close()
        _delete(app, window)
    return {
        "paint_times": paint_times,
        "paint_jaw": paint_jaw,
        "presented_times": presented,
        "made": made,
        "arrived": arrived,
        "paints": len(paint_times),
        "input_xruns": xruns,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lipsync_studio.ui.live_probe")
    p.add_argument("--model")
    p.add_argument("--seconds", type=float, required=True)
    args = p.parse_args(argv)
    print(json.dumps(measure(args.model, args.seconds)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
