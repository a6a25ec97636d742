"""Recording: the recorder on the input device with the live block chosen (remembered in the
settings), live conversion of what it hears, and the readouts (level, latency, xruns); a
finished take opens as the clip. ``RecordingSection`` is its part of the Audio box (the input
device, Block, Record, the level and the latency)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from PySide6.QtCore import QObject, QTimer, Signal
from PySide6.QtWidgets import QComboBox, QLabel, QProgressBar, QPushButton, QWidget

from lipsync_studio.errors import AudioDeviceError, LipsyncError, ParameterError
from lipsync_studio.io.audio_device import Recorder, RecordingStats, recording_path
from lipsync_studio.io.latency import LiveLatency
from lipsync_studio.pipeline.live import BLOCK_MS_CHOICES, block_frames, live_config
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.microphone import RECORDING
from lipsync_studio.ui.playback import NO_INPUT
from lipsync_studio.ui.settings import Settings
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.toggles import show_toggle
from lipsync_studio.ui.widgets import fill_combo, form_on
from lipsync_studio.ui.workers import LiveWorker

READOUT_MS = 16
"""How often the level and latency readouts are refreshed while recording."""


class RecordingSection(QWidget):
    """The input device, Block, Record, the level meter and the latency readout.

    Signals
    -------
    recordToggled(bool) : Record (True) or Stop recording (False) was clicked
    """

    recordToggled = Signal(bool)

    def __init__(
        self, state: AppState, report_error: Callable[[str], None], parent: QWidget | None = None
    ) -> None:
        super().__init__(parent)
        self.state = state
        self.input_device = QComboBox()
        self.block_size = QComboBox()
        self.block_size.setToolTip(
            "Live input block: shorter blocks move the mouth sooner, longer ones ride out a busy machine"
        )
        for ms in BLOCK_MS_CHOICES:
            self.block_size.addItem(f"{ms} ms", ms)
        self.record_button = QPushButton("Record")
        self.record_button.setCheckable(True)
        self.level = QProgressBar()
        self.level.setRange(0, 100)
        self.level.setTextVisible(False)
        self.level.setMaximumHeight(10)
        self.latency = QLabel("")
        self.latency.setWordWrap(True)
        self.form = form_on(self)
        self.form.setContentsMargins(0, 0, 0, 0)
        self.form.addRow("Input", self.input_device)
        self.form.addRow("Block", self.block_size)
        self.form.addRow(self.record_button)
        self.form.addRow("Level", self.level)
        self.form.addRow(self.latency)
        self._recording = False

        def block_chosen(index: int) -> None:
            try:
                state.set_block_ms(int(self.block_size.itemData(index)))
            except ParameterError as exc:
                report_error(str(exc))
                self.show_block(state.block_ms)

        self.input_device.currentTextChanged.connect(state.set_input_device)
        self.block_size.currentIndexChanged.connect(block_chosen)
        self.record_button.toggled.connect(self.recordToggled)
        state.devicesChanged.connect(self._devices_found)
        state.inputChanged.connect(lambda name: fill_combo(self.input_device, state.inputs, name))
        state.blockChanged.connect(self.show_block)
        self.show_block(state.block_ms)

    def _devices_found(self) -> None:
        s = self.state
        fill_combo(self.input_device, s.inputs, s.input_device)
        self.record_button.setEnabled(bool(s.inputs))
        self.record_button.setToolTip("" if s.inputs else NO_INPUT)
        if not self._recording:
            self.latency.setText("" if s.inputs else NO_INPUT)

    def show_block(self, block_ms: int) -> None:
        """Block shows ``block_ms`` (without emitting)."""
        self.block_size.blockSignals(True)
        self.block_size.setCurrentIndex(self.block_size.findData(block_ms))
        self.block_size.blockSignals(False)

    def show_recording(self, on: bool) -> None:
        """Record reads Stop recording while a take records; Block is fixed until it ends."""
        self._recording = on
        self.block_size.setEnabled(not on)
        show_toggle(self.record_button, on=on, on_text="Stop recording", off_text="Record")
        if not on:
            self.level.setValue(0)

    def show_readout(self, level: float, latency: LiveLatency) -> None:
        """The input level (0..1) and where the live path's latency goes."""
        self.level.setValue(int(100 * min(level, 1.0)))
        self.latency.setText(
            f"block {latency.block_ms:.0f} ms + device {latency.device_ms:.0f} ms, algorithmic "
            f"{latency.algorithmic_ms:.0f} ms, compute {latency.compute_ms:.1f} ms/block · "
            f"xruns {latency.xruns} · {latency.recorded_seconds:.1f} s"
        )


class RecordingController(QObject):
    """Records to a WAV in the user data folder while a ``LiveWorker`` converts it causally.

    Parameters
    ----------
    state : the app state: the pipeline, the input device and block, the microphone
    section : the recording rows of the Audio box
    feedback : where errors and news go
    settings : where the block chosen is remembered

    Signals
    -------
    liveStarted(object) : a recording began; the ``LiveWorker`` converting it (the Stream panel
        sends its frames)
    """

    liveStarted = Signal(object)

    def __init__(
        self,
        state: AppState,
        section: RecordingSection,
        feedback: Feedback,
        settings: Settings,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.state, self.section, self.feedback = state, section, feedback
        self.recorder: Recorder | None = None
        self.live_worker: LiveWorker | None = None
        self.last_recording: RecordingStats | None = None
        self.readouts = QTimer(self)
        self.readouts.setInterval(READOUT_MS)
        self.readouts.timeout.connect(self.tick)
        section.recordToggled.connect(lambda on: self.start() if on else self.stop())
        state.blockChanged.connect(settings.save_block_ms)

    def start(self, path: str | Path | None = None) -> bool:
        """Record from the input device to ``path`` (a new file in the user data folder by
        default), converting live; False, with a message, when it cannot start."""
        state, pipeline = self.state, self.state.pipeline
        if pipeline is None or self.recorder is not None:
            self.section.show_recording(self.recorder is not None)
            return False
        refusal = state.microphone.request(RECORDING)
        if refusal:
            self.feedback.error(refusal)
            self.section.show_recording(False)
            return False
        from lipsync_studio.resources import user_data_dir

        target = Path(path) if path else recording_path(user_data_dir() / "recordings")
        try:
            # The trajectory method needs the whole clip; live frames come from a causal one.
            session = pipeline.stream(live_config(state.convert_config))
            recorder = Recorder(
                target, device=state.input_device or None, blocksize=block_frames(state.block_ms)
            )
            recorder.start()
        except LipsyncError as exc:
            state.microphone.release(RECORDING)
            self.feedback.error(f"{exc}; recording is off")
            self.section.show_recording(False)
            return False
        self.recorder = recorder
        self.live_worker = LiveWorker(recorder, session, self)
        self.live_worker.frames.connect(lambda weights, _ms: state.show_live_frame(weights))
        self.live_worker.failed.connect(self.feedback.error)
        self.liveStarted.emit(self.live_worker)
        self.live_worker.start()
        self.section.show_recording(True)
        self.readouts.start()
        self.feedback.status(f"recording to {target}…")
        return True

    def tick(self) -> None:
        """One turn of the readouts while recording: refresh them, or notice the device is gone."""
        if self.recorder is None:
            self.readouts.stop()
        elif self.recorder.device_lost:
            self._input_lost()
        else:
            self._show_readout()

    def _input_lost(self) -> None:
        """The input device went away mid-recording: keep the WAV so far, say so, and open it."""
        rec = self.recorder
        name = rec.device.name if rec is not None else "?"
        path = self.stop()
        seconds = self.last_recording.seconds if path is not None and self.last_recording else 0.0
        where = f"the {seconds:.1f} s recorded so far are kept in {path}" if path else "nothing was kept"
        self.feedback.error(
            f"recording stopped: the input device {name!r} went away; {where}. "
            "Use Playback > Refresh devices to find it again"
        )

    def _show_readout(self) -> None:
        rec, live, pipeline = self.recorder, self.live_worker, self.state.pipeline
        if rec is None or live is None or pipeline is None:
            return
        fc = pipeline.model.feature_config
        latency = LiveLatency.of(
            rec,
            win_length=fc.win_length,
            feature_rate=fc.sample_rate,
            blocks=live.blocks,
            compute_seconds=live.compute_seconds,
        )
        self.section.show_readout(rec.level, latency)

    def stop(self) -> Path | None:
        """Stop, finish the WAV, and open it as the clip (converted offline); returns its path."""
        rec, live = self.recorder, self.live_worker
        if rec is None:
            return None
        self.recorder = None
        self.readouts.stop()
        try:
            stats = rec.stop()
        except AudioDeviceError as exc:
            self.feedback.error(str(exc))
            stats = None
        if live is not None:
            live.wait()
            self.live_worker = None
            live.deleteLater()
        self.state.microphone.release(RECORDING)
        self.section.show_recording(False)
        if stats is None:
            return None
        self.last_recording = stats
        self.feedback.status(f"recorded {stats.seconds:.2f} s to {stats.path} ({stats.xruns} xruns)", 10000)
        if stats.frames > 0:
            self.state.set_audio(str(stats.path))
        return stats.path
