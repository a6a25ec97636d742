"""Voice calibration in the app: calibrate the model to a voice from audio files or from 20 s
of the microphone, save and load the calibration, and clear it; ``VoiceSection`` is the Voice box.

The calibration (``Pipeline.calibrate``, MAP adaptation of the GMMs' audio means) and every
file read or written run on a ``VoiceJob`` thread; the main thread puts what it returns into
the state as the active calibration (``AppState.set_calibration``), and the clip converts again.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from PySide6.QtCore import QObject, QThread, QTimer, Signal
from PySide6.QtWidgets import QFileDialog, QGroupBox, QLabel, QPushButton, QWidget

from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.errors import LipsyncError
from lipsync_studio.io.audio import load_audio
from lipsync_studio.io.audio_device import Recorder, recording_path
from lipsync_studio.io.voice_file import describe_voice, load_voice, save_voice
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.loading import AUDIO_FILTER
from lipsync_studio.ui.microphone import CALIBRATING
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.widgets import button_row, form_on, progress_row

logger = logging.getLogger(__name__)

MICROPHONE_SECONDS = 20.0
"""How much of the microphone a calibration listens to: 20 s or more adapts well."""
COUNTDOWN_MS = 100
"""How often the countdown of a microphone take is refreshed."""
VOICE_FILTER = "Voice calibrations (*.npz);;All files (*)"


def voice_text(voice: dict[str, Any], *, vtln: str = "auto") -> str:
    """The Voice box's line for a pipeline's ``voice``: which calibration is active and from
    what (``io.voice_file.describe_voice``), and the file or recordings it came from."""
    said = describe_voice(voice, vtln=vtln)
    said = said[:1].upper() + said[1:]
    if not voice:
        return said
    files = voice.get("files")
    path = voice.get("path")
    if isinstance(files, list) and len(files) > 1:
        source = f"{Path(str(files[0])).name} + {len(files) - 1} more"
    else:
        source = Path(str(path)).name if path else "not saved"
    return f"{said} ({source})"


class VoiceSection(QGroupBox):
    """The Voice box: which calibration is active and from what, Calibrate…, Microphone (20 s),
    Clear, and the bar of a take or a calibration with Cancel.

    Signals
    -------
    filesRequested(), microphoneRequested(), clearRequested(), cancelRequested()
    """

    filesRequested = Signal()
    microphoneRequested = Signal()
    clearRequested = Signal()
    cancelRequested = Signal()

    def __init__(self, state: AppState, parent: QWidget | None = None) -> None:
        super().__init__("Voice", parent)
        self.state = state
        self.label = QLabel(voice_text({}, vtln=state.convert_config.vtln))
        self.label.setWordWrap(True)
        self.label.setToolTip(
            "A calibration from speech moves where each GMM mixture listens to this voice (its "
            "vocal-tract warp and MAP adaptation of the audio means); one from video (File > New "
            "speaker > Adapt) adapts the mapping to the speaker's own face too"
        )
        self.calibrate_button = QPushButton("Calibrate…")
        self.calibrate_button.setToolTip("Calibrate to the voice in one or more audio files (5 s or more)")
        self.microphone_button = QPushButton("Microphone (20 s)")
        self.microphone_button.setToolTip("Record 20 s from the input device, then calibrate to it")
        self.clear_button = QPushButton("Clear")
        self.clear_button.setEnabled(False)
        self.progress_row, self.bar, self.cancel_button = progress_row()
        form = form_on(self)
        form.addRow(self.label)
        form.addRow(button_row(self.calibrate_button, self.microphone_button, self.clear_button))
        form.addRow(self.progress_row)
        self.calibrate_button.clicked.connect(self.filesRequested)
        self.microphone_button.clicked.connect(self.microphoneRequested)
        self.clear_button.clicked.connect(self.clearRequested)
        self.cancel_button.clicked.connect(self.cancelRequested)
        state.pipelineChanged.connect(self.show_calibration)
        state.calibrationChanged.connect(lambda _: self.show_calibration())
        state.conversionChanged.connect(self.show_calibration)

    def show_calibration(self) -> None:
        """Say which calibration is active and from what; Clear works when one is."""
        voice = self.state.calibration
        self.label.setText(voice_text(voice, vtln=self.state.convert_config.vtln))
        self.clear_button.setEnabled(bool(voice))

    def show_progress(self, text: str, done: int, total: int) -> None:
        """The bar: a countdown (``done`` of ``total`` tenths of a second, with Cancel), or busy
        (``total`` 0) while calibrating."""
        self.progress_row.setVisible(True)
        self.bar.setRange(0, max(total, 0))
        self.bar.setValue(done)
        self.bar.setFormat(text)
        self.cancel_button.setVisible(total > 0)

    def hide_progress(self) -> None:
        self.progress_row.setVisible(False)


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
    """Makes, saves, loads and clears the active calibration, with at most one ``VoiceJob`` at a
    time.

    A calibration is made from the model as trained (``state.trained_pipeline``) and becomes the
    state's active one (``AppState.set_calibration``); the state says so (``calibrationChanged``).

    Parameters
    ----------
    state : the app state: the model, its calibration, the input device and the microphone
    section : the Voice box
    feedback : where errors and news go
    dialog_parent : the widget the file pickers open over

    Signals
    -------
    saved(object) : the Path a voice file was written to
    failed(str) : a voice job failed or was refused (the message is in the status bar too)
    """

    saved = Signal(object)
    failed = Signal(str)

    def __init__(
        self,
        state: AppState,
        section: VoiceSection,
        feedback: Feedback,
        dialog_parent: QWidget,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.state, self.section, self.feedback, self.dialog_parent = state, section, feedback, dialog_parent
        self.job: VoiceJob | None = None
        self.recorder: Recorder | None = None
        self._take_seconds = MICROPHONE_SECONDS
        self._cancelled = threading.Event()
        self._countdown = QTimer(self)
        self._countdown.setInterval(COUNTDOWN_MS)
        self._countdown.timeout.connect(self._count_down)
        section.filesRequested.connect(self.choose_files)
        section.microphoneRequested.connect(lambda: self.calibrate_from_microphone())
        section.clearRequested.connect(self.clear)
        section.cancelRequested.connect(self.cancel)

    @property
    def busy(self) -> bool:
        return self.job is not None or self.recorder is not None

    # -- what the user starts ------------------------------------------------------------------
    def choose_files(self) -> None:
        paths, _ = QFileDialog.getOpenFileNames(
            self.dialog_parent, "Calibrate to the voice in", "", AUDIO_FILTER
        )
        if paths:
            self.calibrate_from_files(paths)

    def choose_save(self) -> None:
        if self._refused_uncalibrated():
            return
        path, _ = QFileDialog.getSaveFileName(self.dialog_parent, "Save voice", "voice.npz", VOICE_FILTER)
        if path:
            self.save(path)

    def choose_load(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self.dialog_parent, "Load voice", "", VOICE_FILTER)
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
        base = self._ready("calibrate")
        if base is None:
            return False
        refusal = self.state.microphone.request(CALIBRATING)
        if refusal:
            return self._refuse(refusal)
        from lipsync_studio.resources import user_data_dir

        target = recording_path(user_data_dir() / "recordings")
        try:
            recorder = Recorder(target, device=self.state.input_device or None)
            recorder.start()
        except LipsyncError as exc:
            self.state.microphone.release(CALIBRATING)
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
        self.section.show_progress(f"speak: {seconds:.0f} s left", 0, int(seconds * 10))
        self._countdown.start()
        return True

    def save(self, path: str | Path) -> bool:
        """Write the active calibration to ``path`` on a thread (``voice_file.save_voice``)."""
        if self._refused_uncalibrated():
            return False
        base = self._ready("save the voice")
        pipeline = self.state.pipeline
        if base is None or pipeline is None:
            return False
        target = Path(path)
        self._start(lambda: save_voice(target, pipeline.model, base=base.model), "saving the voice", "")
        return True

    def load(self, path: str | Path) -> bool:
        """Read a voice file for this model on a thread and make it the active calibration; a
        voice made for another model is refused with a message and changes nothing."""
        base = self._ready("load a voice")
        if base is None:
            return False
        source = Path(path)
        self._start(lambda: _load(base, source), "loading the voice", f"loading {source.name}…")
        return True

    def clear(self) -> None:
        """Back to the model as trained; the clip is converted again."""
        if not self.state.calibrated:
            return
        self.state.set_calibration(None)
        self.feedback.status("calibration cleared: the model as trained", 8000)

    def cancel(self) -> None:
        """Stop a microphone take before it is long enough: nothing is calibrated."""
        if self.recorder is not None:
            self._cancelled.set()
            self._stop_take()

    # -- on the main thread, as jobs end ---------------------------------------------------------
    def _ready(self, what: str) -> Pipeline | None:
        base = self.state.trained_pipeline
        if base is None or self.state.pipeline is None:
            self._refuse(f"the model is still loading; {what} once it is")
            return None
        if self.busy:
            self._refuse(f"a voice job is running; wait for it before you {what}")
            return None
        return base

    def _refuse(self, text: str) -> bool:
        self.feedback.error(text)
        self.failed.emit(text)
        return False

    def _refused_uncalibrated(self) -> bool:
        if self.state.calibrated:
            return False
        self._refuse("no voice calibration to save: calibrate to a voice first")
        return True

    def _start(self, job: Callable[[], object], what: str, status: str) -> None:
        base = self.state.trained_pipeline
        self.job = VoiceJob(job, what, self)
        self.job.done.connect(lambda result: self._done(base, result))
        self.job.failed.connect(self._refuse)
        self.job.finished.connect(self._finished)
        if status:
            self.feedback.status(status)
        if what == "calibrating" and self.recorder is None:
            self.section.show_progress("calibrating…", 0, 0)
        self.job.start()

    def _count_down(self) -> None:
        rec = self.recorder
        if rec is None:
            return
        heard = rec.frames_written / rec.sample_rate
        left = max(self._take_seconds - heard, 0.0)
        self.section.show_progress(f"speak: {left:.0f} s left", int(10 * heard), int(10 * self._take_seconds))
        if rec.device_lost or left <= 0.0:
            self._stop_take()
            if not self._cancelled.is_set():
                self.section.show_progress("calibrating…", 0, 0)
                self.feedback.status(f"heard {heard:.1f} s; calibrating…")

    def _stop_take(self) -> None:
        rec, self.recorder = self.recorder, None
        self._countdown.stop()
        if rec is not None:
            try:
                rec.stop()  # ends the job's drain; it then calibrates on the WAV
            except LipsyncError as exc:
                self._cancelled.set()
                self._refuse(str(exc))
        self.state.microphone.release(CALIBRATING)

    def _done(self, base: Pipeline | None, result: object) -> None:
        if isinstance(result, Path):
            self.feedback.status(f"voice saved to {result}", 8000)
            self.saved.emit(result)
            return
        if not isinstance(result, AudioVisualModel):
            self.feedback.status("calibration cancelled; nothing changed", 8000)
            return
        if base is None or base is not self.state.trained_pipeline:
            self._refuse("calibration dropped: another model was opened meanwhile; calibrate again")
            return
        self.state.set_calibration(base.with_model(result))
        self.feedback.status(f"calibrated to {result.meta['voice'].get('seconds', 0):.1f} s of speech", 8000)

    def _finished(self) -> None:
        job, self.job = self.job, None
        self.section.hide_progress()
        if job is not None:
            job.deleteLater()

    def shutdown(self) -> None:
        """Stop a microphone take and wait for a job in flight; what it made is dropped."""
        self.cancel()
        if self.job is not None:
            self.job.wait()
