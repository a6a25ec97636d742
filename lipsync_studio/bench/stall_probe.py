"""Measure the worst event-loop stall of the real window while a 60 s file converts and L retrains.

A ``QTimer`` fires every ``PROBE_MS``; a stall is how much later than that a tick arrives.
Run as ``python -m lipsync_studio.bench.stall_probe [--model M]``: prints one JSON object.
``bench.gui`` runs it in a child process with a display of its own (``rigs.private_display``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.bench.stall_trace import StackSampler

PROBE_MS = 5
PLAY_SECONDS = 4.0
"""How long playback is measured for, with one head and in Compare mode."""
RETRAIN_CAP_SECONDS = 60.0
"""Retraining is watched for at most this long, then cancelled (the stall is what is measured)."""


class StallProbe:
    """Records the largest gap between timer ticks beyond the interval, in ms.

    With a ``sampler`` (``stall_trace.StackSampler``), ``worst_trace`` says what the GUI thread
    was doing during the worst gap.
    """

    def __init__(self, sampler: StackSampler | None = None) -> None:
        from PySide6.QtCore import QTimer

        self.timer = QTimer()
        self.timer.setInterval(PROBE_MS)
        self.timer.timeout.connect(self._tick)
        self.sampler = sampler
        self.worst_ms = 0.0
        self.worst_trace: dict[str, object] = {}
        self.ticks = 0
        self._started = self._last = 0.0

    def start(self) -> None:
        self.worst_ms, self.worst_trace, self.ticks = 0.0, {}, 0
        self._started = self._last = time.perf_counter()
        self.timer.start()

    def stop(self) -> float:
        self.timer.stop()
        return self.worst_ms

    def _tick(self) -> None:
        now = time.perf_counter()
        late = 1000.0 * (now - self._last) - PROBE_MS
        if late > self.worst_ms:
            self.worst_ms = late
            if self.sampler is not None:
                self.worst_trace = {"at_seconds": round(self._last - self._started, 3)}
                self.worst_trace.update(self.sampler.during(self._last, now))
        self._last = now
        self.ticks += 1


SETTLE_SECONDS = 0.5
"""How long the window is left alone after its redraws are done, before a phase is watched."""


def _settle(app: Any, window: Any) -> None:
    """Run the event loop until the window's queued redraws have run, then ``SETTLE_SECONDS``."""
    run_until(app, lambda: not window.pacer.pending(), 30)
    run_until(app, lambda: False, SETTLE_SECONDS)


def run_until(app: Any, done: Any, seconds: float) -> bool:
    """Run the event loop until ``done()`` or ``seconds`` have passed; whether it is done."""
    deadline = time.perf_counter() + seconds
    while not done() and time.perf_counter() < deadline:
        app.processEvents()
        time.sleep(0.001)
    return bool(done())


def _play(app: Any, window: Any, seconds: float) -> dict[str, float]:
    """Move the playhead as playback would for ``seconds`` (a wall clock standing in for the audio
    clock, which needs a sound device) and time what each step costs the event loop."""
    from lipsync_studio.ui.playback import CLOCK_MS

    probe = StallProbe()
    view = window.head_view.surface
    drawn0, heads0 = view.frames_drawn, view.head_draws
    probe.start()
    start = time.perf_counter()
    t0 = window.state.position
    audio = window.state.audio
    duration = audio.seconds if audio is not None else seconds
    next_step = start
    while time.perf_counter() - start < seconds:
        now = time.perf_counter()
        if now >= next_step:
            window.state.set_position((t0 + now - start) % max(duration, 1e-3))
            next_step = now + CLOCK_MS / 1000.0
        app.processEvents()
        time.sleep(0.001)
    elapsed = time.perf_counter() - start
    heads = max(len(window.head_view.weights), 1)
    return {
        "stall_ms": round(probe.stop(), 1),
        "frames_per_s": round((view.frames_drawn - drawn0) / elapsed, 1),
        "updates_per_s_per_head": round((view.head_draws - heads0) / heads / elapsed, 1),
        "heads": heads,
    }


HOST_UPDATES = 60


def host_cost(app: Any) -> dict[str, dict[str, float]]:
    """What one playhead update costs the event loop in a window whose GL view is a
    ``QOpenGLWidget``, against a ``QOpenGLWindow`` in a window container (what the app uses).

    Each window is 1400x900 with a GL view that only clears, a pyqtgraph plot with a playhead
    line, and a label; an update moves the line and changes the label's text, then the event
    loop runs until the repaint is on screen. With a QOpenGLWidget Qt composes the whole
    window through OpenGL, which on a software rasteriser is the cost measured here.
    """
    import pyqtgraph as pg
    from PySide6.QtOpenGL import QOpenGLWindow
    from PySide6.QtOpenGLWidgets import QOpenGLWidget
    from PySide6.QtWidgets import QLabel, QMainWindow, QVBoxLayout, QWidget

    def clear(gl: Any) -> None:
        f = gl.context().functions()
        f.glClearColor(0.2, 0.2, 0.2, 1.0)
        f.glClear(0x4000)  # GL_COLOR_BUFFER_BIT

    class ClearWidget(QOpenGLWidget):
        def paintGL(self) -> None:
            clear(self)

    class ClearWindow(QOpenGLWindow):
        def paintGL(self) -> None:
            clear(self)

    out: dict[str, dict[str, float]] = {}
    for kind in ("qopenglwidget", "qopenglwindow"):
        window = QMainWindow()
        central = QWidget()
        layout = QVBoxLayout(central)
        gl_window = ClearWindow() if kind == "qopenglwindow" else None
        view = ClearWidget() if gl_window is None else QWidget.createWindowContainer(gl_window)
        layout.addWidget(view, 3)
        plot = pg.PlotWidget()
        plot.plot(np.sin(np.linspace(0.0, 60.0, 2000)))
        line = plot.addLine(x=0)
        layout.addWidget(plot, 2)
        label = QLabel("")
        layout.addWidget(label)
        window.setCentralWidget(central)
        window.resize(1400, 900)
        window.show()
        run_until(app, lambda: False, 1.0)
        costs = []
        for k in range(HOST_UPDATES):
            start = time.perf_counter()
            label.setText(f"{k / 10:.2f} s")
            line.setValue(k * 30)
            app.processEvents()
            app.processEvents()
            costs.append(1000.0 * (time.perf_counter() - start))
            time.sleep(0.02)
        out[kind] = {"median_ms": round(float(np.median(costs)), 2), "max_ms": round(max(costs), 2)}
        window.close()
        delete_now(app, window)
    return out


def measure(
    model: str | None = None,
    seconds: float = 60.0,
    utterance: str | None = None,
    retrain_cap: float = RETRAIN_CAP_SECONDS,
    *,
    trace: bool = False,
) -> dict[str, Any]:
    """Open the window, convert a ``seconds``-long clip, then train a new L; report the stalls.

    With ``trace``, ``stall_traces`` says what the GUI thread was doing during each phase's
    worst stall (``stall_trace``).

    ``gui_max_stall_ms`` is the worst of the conversion and the training phases; the start-up
    phase (window shown, warm-up conversion) is ``startup_stall_ms``, and ``load_average`` the
    machine's 1-minute load at the start and end, to judge figures from a shared machine.

    ``compare_toggle_stall_ms`` is the worst stall while Compare is switched on (and off), until
    the window has redrawn every head: the one paint that draws all the heads at once.

    ``playhead_update_cost`` is ``host_cost``: why the head view is a GL window, not a widget.
    Playback is measured too, with one head (``playback``) and in Compare mode (``compare``) on
    ``utterance`` (a corpus clip with its landmark track, so three heads; without one, the long
    clip with two heads): the worst stall while the playhead moves, the frames shown per second
    (paints after which every head shows a newer frame) and how often each head is redrawn.
    With an utterance, one head is measured on it too (``playback_utterance``: the long clip's
    plots cost more to repaint), and ``compare_vs_one_head`` is how often each head is redrawn
    in Compare mode over how often one head is, on the same clip in the same run.
    """
    import soundfile as sf

    from lipsync_studio.config import SHIPPED_HISTORIES
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.resources import demo_audio_path
    from lipsync_studio.ui.app import application

    app = application()
    out: dict[str, Any] = {"probe_interval_ms": PROBE_MS, "clip_seconds": seconds}
    load_start = _load_average()
    out["playhead_update_cost"] = host_cost(app)
    with tempfile.TemporaryDirectory() as tmp:
        demo = load_audio(demo_audio_path())
        reps = int(np.ceil(seconds * demo.sample_rate / len(demo.samples)))
        clip = np.tile(demo.samples, reps)[: int(seconds * demo.sample_rate)]
        wav = Path(tmp) / "long.wav"
        sf.write(str(wav), clip, demo.sample_rate)
        window = probe_window(model, Path(tmp))
        sampler = StackSampler() if trace else None
        if sampler is not None:
            sampler.start()
        probe = StallProbe(sampler)
        traces: dict[str, object] = {}
        probe.start()
        start = time.perf_counter()
        window.show()
        # Start-up (first paint, the worker's warm-up conversion) is reported on its own: the
        # 50 ms budget is for the window while a file converts or L retrains.
        run_until(app, lambda: window.worker.warm_ups_done > 0, 120)
        run_until(app, lambda: False, 1.0)
        out["startup_seconds"] = round(time.perf_counter() - start, 2)
        out["startup_stall_ms"] = round(probe.stop(), 1)
        traces["startup"] = probe.worst_trace
        drawn: list[bool] = []
        window.display.resultsDrawn.connect(lambda: drawn.append(True))
        probe.start()
        start = time.perf_counter()
        window.loading.open_audio(wav)
        ok = run_until(app, lambda: bool(drawn), 600)
        out["convert_seconds"] = round(time.perf_counter() - start, 2)
        out["convert_stall_ms"] = round(probe.stop(), 1)
        traces["convert"] = probe.worst_trace
        out["convert_ok"] = ok
        out["playback"] = _play(app, window, PLAY_SECONDS)
        if utterance:
            drawn.clear()
            window.loading.open_audio(utterance)
            run_until(app, lambda: bool(drawn), 120)
            run_until(app, lambda: False, 0.5)
            out["playback_utterance"] = _play(app, window, PLAY_SECONDS)
        toggles = {}
        probe.start()
        window.state.set_compare(True)
        _settle(app, window)
        toggles["on"] = round(probe.stop(), 1)
        traces["compare_on"] = probe.worst_trace
        out["compare"] = _play(app, window, PLAY_SECONDS)
        one_head = out.get("playback_utterance", out["playback"])["updates_per_s_per_head"]
        out["compare_vs_one_head"] = round(out["compare"]["updates_per_s_per_head"] / max(one_head, 1e-9), 2)
        # Back to one head, drawn whole, before the training is watched: the toggle's redraw is
        # its own figure, not the training's.
        probe.start()
        window.state.set_compare(False)
        _settle(app, window)
        toggles["off"] = round(probe.stop(), 1)
        traces["compare_off"] = probe.worst_trace
        out["compare_toggle_stall_ms"] = toggles
        histories = window.state.histories
        new = next(h for h in range(2, 100) if h not in histories and h not in SHIPPED_HISTORIES)
        done: list[int] = []
        training = window.training
        training.trainingDone.connect(done.append)
        probe.start()
        start = time.perf_counter()
        training.choose(str(new))
        trained = run_until(app, lambda: bool(done) or training.retrain is None, retrain_cap)
        if not done and training.retrain is not None:
            training.cancel()
            run_until(app, lambda: training.retrain is None, 60)
        # The phase the stall is watched over: the training, and its cancelling when capped.
        out["retrain_seconds"] = round(time.perf_counter() - start, 2)
        out["retrain_stall_ms"] = round(probe.stop(), 1)
        traces["retrain"] = probe.worst_trace
        out["retrain_completed"] = bool(done)
        out["retrain_history"] = new
        errors = window.feedback.errors
        if not trained or not done:
            out["retrain_note"] = (
                errors[-1] if errors else (f"cancelled after {retrain_cap:.0f} s of training")
            )
        window.close()
        delete_now(app, window)
        if sampler is not None:
            sampler.stop()
            out["stall_traces"] = traces
    out["gui_max_stall_ms"] = max(out["convert_stall_ms"], out["retrain_stall_ms"])
    out["load_average"] = [load_start, _load_average()]
    return out


PROBE_WINDOW = (1400, 900)
"""The size of the window the probes measure."""


def probe_window(model: str | None, folder: Path) -> Any:
    """A main window on ``model`` (the bundled one by default) of ``PROBE_WINDOW``, not shown
    yet, its settings and L cache in ``folder`` (a fresh temporary one: nothing remembered)."""
    from PySide6.QtCore import QSettings

    from lipsync_studio.ui.main_window import MainWindow

    settings = QSettings(str(folder / "probe.ini"), QSettings.Format.IniFormat)
    window = MainWindow(model=model, settings=settings, retrain_options={"cache_dir": folder / "cache"})
    window.resize(*PROBE_WINDOW)
    return window


def delete_now(app: Any, window: Any) -> None:
    """Delete a window now, while the QApplication exists (deleteLater alone waits for an event
    loop; a GL widget freed after the application is gone crashed the probe on exit)."""
    from PySide6.QtCore import QEvent

    window.deleteLater()
    app.sendPostedEvents(None, QEvent.Type.DeferredDelete)
    app.processEvents()


def _load_average() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lipsync_studio.bench.stall_probe")
    p.add_argument("--model")
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--retrain-cap", type=float, default=RETRAIN_CAP_SECONDS)
    p.add_argument("--utterance", help="a corpus clip with its landmark track, for Compare mode")
    p.add_argument("--trace", action="store_true", help="say what the GUI thread did in each worst stall")
    args = p.parse_args(argv)
    print(json.dumps(measure(args.model, args.seconds, args.utterance, args.retrain_cap, trace=args.trace)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
