"""Recording: the recorder on the input device with the live block size chosen in the controls
(remembered in the settings), live conversion of what it hears, and the readouts (level,
latency, xruns); a finished take opens as the window's clip."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from PySide6.QtCore import QObject

from lipsync_studio.errors import AudioDeviceError, LipsyncError
from lipsync_studio.io.audio_device import Recorder, RecordingStats, recording_path
from lipsync_studio.io.latency import LiveLatency
from lipsync_studio.pipeline.live import BLOCK_MS_CHOICES, block_frames, default_block_ms
from lipsync_studio.ui.toggles import show_toggle
from lipsync_studio.ui.workers import LiveWorker

if TYPE_CHECKING:
    from lipsync_studio.ui.main_window import MainWindow


class RecordingController(QObject):
    """Records to a WAV in the user data folder while a ``LiveWorker`` converts it causally.

    Parameters
    ----------
    window : the main window whose pipeline, state, settings and controls this uses

    Attributes
    ----------
    block_ms : the live input block in ms (the controls' Block), for the next recording
    """

    def __init__(self, window: MainWindow) -> None:
        super().__init__(window)
        self.window = window
        self.recorder: Recorder | None = None
        self.live_worker: LiveWorker | None = None
        self.last_recording: RecordingStats | None = None
        saved = window.settings.block_ms(default_block_ms())
        self.block_ms = saved if saved in BLOCK_MS_CHOICES else default_block_ms()
        block = window.controls.block_size
        block.setCurrentIndex(block.findData(self.block_ms))
        block.currentIndexChanged.connect(self._block_chosen)
        window.controls.record_button.toggled.connect(self._record_toggled)

    def _block_chosen(self, index: int) -> None:
        ms = self.window.controls.block_size.itemData(index)
        if ms is not None:
            self.block_ms = int(ms)
            self.window.settings.save_block_ms(self.block_ms)

    def _record_toggled(self, on: bool) -> None:
        if on:
            self.start()
        else:
            self.stop()

    def start(self, path: str | Path | None = None) -> bool:
        """Record from the input device to ``path`` (a new file in the user data folder by
        default), converting live; False, with a message, when it cannot start."""
        w = self.window
        if w.pipeline is None or self.recorder is not None:
            return False
        if w.voice.recorder is not None:
            w.show_error("the microphone is calibrating the voice; wait for it or cancel it first")
            self._set_record_button(False)
            return False
        from lipsync_studio.resources import user_data_dir

        target = Path(path) if path else recording_path(user_data_dir() / "recordings")
        config = w.state.convert_config
        if config.method == "trajectory":
            # The trajectory method needs the whole clip; live frames come from the causal one.
            config = dataclasses.replace(config, method="proposed")
        try:
            session = w.pipeline.stream(config)
            recorder = Recorder(
                target, device=w.state.input_device or None, blocksize=block_frames(self.block_ms)
            )
            recorder.start()
        except LipsyncError as exc:
            w.show_error(f"{exc}; recording is off")
            self._set_record_button(False)
            return False
        self.recorder = recorder
        self.live_worker = LiveWorker(recorder, session, self)
        self.live_worker.frames.connect(lambda weights, _ms: w.state.liveFrame.emit(weights))
        self.live_worker.failed.connect(w.show_error)
        w.stream.follow_live(self.live_worker)
        self.live_worker.start()
        self._set_record_button(True)
        w.statusBar().showMessage(f"recording to {target}…")
        return True

    def tick(self) -> None:
        """One turn of the window's clock: refresh the readouts, or notice the device is gone."""
        if self.recorder is None:
            return
        if self.recorder.device_lost:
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
        self.window.show_error(
            f"recording stopped: the input device {name!r} went away; {where}. "
            "Use Playback > Refresh devices to find it again"
        )

    def _show_readout(self) -> None:
        rec, live, pipeline = self.recorder, self.live_worker, self.window.pipeline
        if rec is None or live is None or pipeline is None:
            return
        controls = self.window.controls
        controls.level.setValue(int(100 * min(rec.level, 1.0)))
        fc = pipeline.model.feature_config
        lat = LiveLatency.of(
            rec,
            win_length=fc.win_length,
            feature_rate=fc.sample_rate,
            blocks=live.blocks,
            compute_seconds=live.compute_seconds,
        )
        controls.latency.setText(
            f"block {lat.block_ms:.0f} ms + device {lat.device_ms:.0f} ms, algorithmic "
            f"{lat.algorithmic_ms:.0f} ms, compute {lat.compute_ms:.1f} ms/block · xruns {lat.xruns} · "
            f"{lat.recorded_seconds:.1f} s"
        )

    def stop(self) -> Path | None:
        """Stop, finish the WAV, and open it for offline conversion; returns its path."""
        rec, live, w = self.recorder, self.live_worker, self.window
        if rec is None:
            return None
        self.recorder = None
        try:
            stats = rec.stop()
        except AudioDeviceError as exc:
            w.show_error(str(exc))
            stats = None
        if live is not None:
            live.wait()
            self.live_worker = None
            live.deleteLater()
        self._set_record_button(False)
        w.controls.level.setValue(0)
        if stats is None:
            return None
        self.last_recording = stats
        w.statusBar().showMessage(
            f"recorded {stats.seconds:.2f} s to {stats.path} ({stats.xruns} xruns)", 10000
        )
        if stats.frames > 0:
            w.open_audio(stats.path)
        return stats.path

    def _set_record_button(self, on: bool) -> None:
        # A recording keeps the block it started with.
        self.window.controls.block_size.setEnabled(not on)
        show_toggle(self.window.controls.record_button, on=on, on_text="Stop recording", off_text="Record")
