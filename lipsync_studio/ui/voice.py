"""Voice calibration in the app: calibrate the model to a voice from audio files or from 20 s
of the microphone, save and load the calibration, and clear it.

The calibration (``Pipeline.calibrate``, MAP adaptation of the GMMs' audio means) and every
file read or written run on a ``VoiceJob`` thread; the main thread installs what it returns as
the window's pipeline, the way ``loading.py`` installs a loaded one, and converts the clip again.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from PySide6.QtCore import QObject, QThread, QTimer, Signal
from PySide6.QtGui import QAction
from PySide6.QtWidgets import QFileDialog, QMenuBar

from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.errors import LipsyncError
from lipsync_studio.io.audio import load_audio
from lipsync_studio.io.audio_device import Recorder, recording_path
from lipsync_studio.io.voice_file import load_voice, save_voice
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.ui.loading import AUDIO_FILTER

if TYPE_CHECKING:
    from lipsync_studio.core.gmm import JointGMM
    from lipsync_studio.ui.main_window import MainWindow

logger = logging.getLogger(__name__)

MICROPHONE_SECONDS = 20.0
"""How much of the microphone a calibration listens to: 20 s or more adapts well."""
COUNTDOWN_MS = 100
"""How often the countdown of a microphone take is refreshed."""
VOICE_FILTER = "Voice calibrations (*.npz);;All files (*)"


def voice_text(voice: dict[str, object]) -> str:
    """The controls' line for a pipeline's ``voice``: calibrated from how much of what, or not."""
    if not voice:
        return "Voice: as trained"
    files = voice.get("files")
    path = voice.get("path")
    if isinstance(files, list) and len(files) > 1:
        source = f"{Path(str(files[0])).name} + {len(files) - 1} more"
    else:
        source = Path(str(path)).name if path else "unnamed"
    seconds = voice.get("seconds")
    heard = f"{seconds:.1f} s" if isinstance(seconds, int | float) else "speech"
    return f"Voice: calibrated from {heard} ({source})"


class VoiceJob(QThread):
    """Run one voice job (read audio and calibrate, read or write a voice file) and report.

    Signals
    -------
    done(object) : what the job returned (an AudioVisualModel, a Path, or None if cancelled)
    failed(str) : a message a person can act on
    """

    done = Signal(object)
    failed = Signal(str)

    def __init__(self, job: Callable[[], object], what: str, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("lipsync-voice-job")
        self.job, self.what = job, what

    def run(self) -> None:
        try:
            result = self.job()
        except LipsyncError as exc:
            self.failed.emit(f"{self.what}: {exc}")
        except Exception as exc:  # noqa: BLE001 - shown to the user, logged with traceback
            logger.exception("%s failed", self.what)
            self.failed.emit(f"{self.what} failed: {exc!r} (see the log file)")
        else:
            self.done.emit(result)


def _calibrate(pipeline: Pipeline, paths: Sequence[Path]) -> AudioVisualModel:
    rate = pipeline.model.feature_config.sample_rate
    model = pipeline.calibrate([load_audio(p, rate) for p in paths])
    model.meta["voice"].update(path=str(paths[0]), files=[str(p) for p in paths])
    return model


def _load(pipeline: Pipeline, path: Path) -> AudioVisualModel:
    model = load_voice(path, pipeline.model)
    # Named by the voice file from now on, not by the recordings it was made from.
    model.meta["voice"].pop("files", None)
    return model


def _drain(recorder: Recorder) -> None:
    """Take the recorder's live blocks until it stops: unread, its queue would fill and the
    writer's final hand-over would wait for a reader forever."""
    for _ in recorder.live_blocks():
        pass


class VoiceController(QObject):
    """Owns the window's voice calibration and at most one ``VoiceJob`` at a time.

    ``base`` is the pipeline as trained (the one the loader installed); the window's pipeline
    is either it or ``base.with_model(calibrated)``.

    Signals
    -------
    voiceChanged(object) : the window's pipeline changed calibration; its ``voice`` dict
    saved(object) : the Path a voice file was written to
    failed(str) : a voice job failed or was refused (the message is in the status bar too)
    """

    voiceChanged = Signal(object)
    saved = Signal(object)
    failed = Signal(str)

    def __init__(self, window: MainWindow) -> None:
        super().__init__(window)
        self.window = window
        self.base: Pipeline | None = None
        self.job: VoiceJob | None = None
        self.recorder: Recorder | None = None
        self._take_seconds = MICROPHONE_SECONDS
        self._cancelled = threading.Event()
        self._countdown = QTimer(self)
        self._countdown.setInterval(COUNTDOWN_MS)
        self._countdown.timeout.connect(self._count_down)
        c = window.controls
        c.calibrate_button.clicked.connect(self.choose_files)
        c.calibrate_mic_button.clicked.connect(lambda: self.calibrate_from_microphone())
        c.clear_voice_button.clicked.connect(self.clear)
        c.voice_cancel.clicked.connect(self.cancel)

    @property
    def calibrated(self) -> bool:
        w = self.window
        return w.pipeline is not None and w.pipeline is not self.base

    @property
    def busy(self) -> bool:
        return self.job is not None or self.recorder is not None

    def add_menu(self, bar: QMenuBar) -> None:
        menu = bar.addMenu("&Voice")
        for text, slot in (
            ("&Calibrate to this voice from files…", self.choose_files),
            ("Calibrate from 20 s of the &microphone", lambda: self.calibrate_from_microphone()),
            ("&Save voice…", self.choose_save),
            ("&Load voice…", self.choose_load),
            ("C&lear calibration", self.clear),
        ):
            action = QAction(text, self)
            action.triggered.connect(slot)
            menu.addAction(action)

    # -- what the user starts ------------------------------------------------------------------
    def choose_files(self) -> None:
        paths, _ = QFileDialog.getOpenFileNames(self.window, "Calibrate to the voice in", "", AUDIO_FILTER)
        if paths:
            self.calibrate_from_files(paths)

    def choose_save(self) -> None:
        if self._refused_uncalibrated():
            return
        path, _ = QFileDialog.getSaveFileName(self.window, "Save voice", "voice.npz", VOICE_FILTER)
        if path:
            self.save(path)

    def choose_load(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self.window, "Load voice", "", VOICE_FILTER)
        if path:
            self.load(path)

    def calibrate_from_files(self, paths: Sequence[str | Path]) -> bool:
        """Calibrate the model as trained to the voice in ``paths`` on a thread; False, with a
        message, when it cannot start."""
        base = self._ready("calibrate")
        if base is None:
            return False
        files = [Path(p) for p in paths]
        names = ", ".join(p.name for p in files[:3]) + (" …" if len(files) > 3 else "")
        self._start(lambda: _calibrate(base, files), "calibrating", f"calibrating to the voice in {names}…")
        return True

    def calibrate_from_microphone(self, seconds: float = MICROPHONE_SECONDS) -> bool:
        """Record ``seconds`` from the input device, with a countdown, then calibrate to it."""
        w = self.window
        base = self._ready("calibrate")
        if base is None:
            return False
        if w.recorder is not None:
            return self._refuse("stop the recording first; the microphone is busy")
        from lipsync_studio.resources import user_data_dir

        target = recording_path(user_data_dir() / "recordings")
        try:
            recorder = Recorder(target, device=w.state.input_device or None)
            recorder.start()
        except LipsyncError as exc:
            return self._refuse(f"{exc}; not calibrated")
        self.recorder, self._take_seconds = recorder, float(seconds)
        self._cancelled.clear()

        def listen_then_calibrate() -> AudioVisualModel | None:
            _drain(recorder)
            if self._cancelled.is_set():
                return None
            return _calibrate(base, [target])

        status = f"speak now: recording {seconds:.0f} s to {target}…"
        self._start(listen_then_calibrate, "calibrating", status)
        w.controls.show_voice_progress(f"speak: {seconds:.0f} s left", 0, int(seconds * 10))
        self._countdown.start()
        return True

    def save(self, path: str | Path) -> bool:
        """Write the current calibration to ``path`` on a thread (``voice_file.save_voice``)."""
        if self._refused_uncalibrated():
            return False
        base = self._ready("save the voice")
        pipeline = self.window.pipeline
        if base is None or pipeline is None:
            return False
        target = Path(path)
        self._start(lambda: save_voice(target, pipeline.model, base=base.model), "saving the voice", "")
        return True

    def load(self, path: str | Path) -> bool:
        """Read a voice file for this model on a thread and install it; a voice made for
        another model is refused with a message and changes nothing."""
        base = self._ready("load a voice")
        if base is None:
            return False
        source = Path(path)
        self._start(lambda: _load(base, source), "loading the voice", f"loading {source.name}…")
        return True

    def clear(self) -> None:
        """Back to the model as trained; the clip is converted again."""
        w = self.window
        if not self.calibrated or self.base is None or w.pipeline is None:
            return
        _carry_new_histories(w.pipeline, self.base)
        self._install(self.base, "calibration cleared: the model as trained")

    def cancel(self) -> None:
        """Stop a microphone take before it is long enough: nothing is calibrated."""
        if self.recorder is not None:
            self._cancelled.set()
            self._stop_take()

    def add_principal(self, history: int, gmm: JointGMM) -> None:
        """A new L was trained for ``base``: a calibrated pipeline gets it too, listening with
        the trained means (as ``load_voice`` does for an L trained after the calibration)."""
        w = self.window
        if self.calibrated and w.pipeline is not None and w.pipeline.model.proposed is not None:
            w.pipeline.model.proposed.add_principal(history, gmm)

    # -- on the main thread, as jobs end ---------------------------------------------------------
    def _ready(self, what: str) -> Pipeline | None:
        if self.base is None or self.window.pipeline is None:
            self._refuse(f"the model is still loading; {what} once it is")
            return None
        if self.busy:
            self._refuse(f"a voice job is running; wait for it before you {what}")
            return None
        return self.base

    def _refuse(self, text: str) -> bool:
        self.window.show_error(text)
        self.failed.emit(text)
        return False

    def _refused_uncalibrated(self) -> bool:
        if self.calibrated:
            return False
        self._refuse("no voice calibration to save: calibrate to a voice first")
        return True

    def _start(self, job: Callable[[], object], what: str, status: str) -> None:
        w, base = self.window, self.base
        self.job = VoiceJob(job, what, self)
        self.job.done.connect(lambda result: self._done(base, result))
        self.job.failed.connect(self._failed)
        self.job.finished.connect(self._finished)
        if status:
            w.statusBar().showMessage(status)
        if what == "calibrating" and self.recorder is None:
            w.controls.show_voice_progress("calibrating…", 0, 0)
        self.job.start()

    def _count_down(self) -> None:
        rec = self.recorder
        if rec is None:
            return
        heard = rec.frames_written / rec.sample_rate
        left = max(self._take_seconds - heard, 0.0)
        self.window.controls.show_voice_progress(
            f"speak: {left:.0f} s left", int(10 * heard), int(10 * self._take_seconds)
        )
        if rec.device_lost or left <= 0.0:
            self._stop_take()
            if not self._cancelled.is_set():
                self.window.controls.show_voice_progress("calibrating…", 0, 0)
                self.window.statusBar().showMessage(f"heard {heard:.1f} s; calibrating…")

    def _stop_take(self) -> None:
        rec, self.recorder = self.recorder, None
        self._countdown.stop()
        if rec is not None:
            try:
                rec.stop()  # ends the job's drain; it then calibrates on the WAV
            except LipsyncError as exc:
                self._cancelled.set()
                self._refuse(str(exc))

    def _done(self, base: Pipeline | None, result: object) -> None:
        w = self.window
        if isinstance(result, Path):
            w.statusBar().showMessage(f"voice saved to {result}", 8000)
            self.saved.emit(result)
            return
        if not isinstance(result, AudioVisualModel):
            w.statusBar().showMessage("calibration cancelled; nothing changed", 8000)
            return
        if base is not self.base or base is None:
            self._refuse("calibration dropped: another model was opened meanwhile; calibrate again")
            return
        calibrated = base.with_model(result)
        _carry_new_histories(base, calibrated)
        self._install(calibrated, f"calibrated to {result.meta['voice'].get('seconds', 0):.1f} s of speech")

    def _failed(self, text: str) -> None:
        self._refuse(text)

    def _finished(self) -> None:
        job, self.job = self.job, None
        self.window.controls.hide_voice_progress()
        if job is not None:
            job.deleteLater()

    def _install(self, pipeline: Pipeline, message: str) -> None:
        w = self.window
        w.pipeline = pipeline
        self._show()
        w.statusBar().showMessage(message, 8000)
        w.request_convert()
        self.voiceChanged.emit(pipeline.voice)

    def _show(self) -> None:
        w = self.window
        voice = w.pipeline.voice if w.pipeline is not None else {}
        w.controls.voice_label.setText(voice_text(voice))
        w.controls.clear_voice_button.setEnabled(bool(voice))

    def model_loaded(self, pipeline: Pipeline) -> None:
        """The loader installed ``pipeline`` (another model or head): the model as trained,
        uncalibrated."""
        self.base = pipeline
        self._show()
        self.voiceChanged.emit({})

    def shutdown(self) -> None:
        """Stop a microphone take and wait for a job in flight; what it made is dropped."""
        self.cancel()
        if self.job is not None:
            self.job.wait()


def _carry_new_histories(source: Pipeline, target: Pipeline) -> None:
    """Principal GMMs ``source`` has for an L that ``target`` lacks (trained meanwhile), so
    that the current L keeps working whichever of the two is installed."""
    have, want = source.model.proposed, target.model.proposed
    if have is None or want is None:
        return
    for history, gmm in have.principal_gmms.items():
        if history not in want.principal_gmms:
            want.add_principal(history, gmm)
