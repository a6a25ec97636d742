"""Playback: the player on the output device, the audio clock that moves the playhead, seeking,
looping, and the device pickers (input and output)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np
from PySide6.QtCore import QObject

from lipsync_studio.errors import AudioDeviceError, LipsyncError
from lipsync_studio.io.audio_device import Player, list_devices, rescan_devices
from lipsync_studio.ui.toggles import show_toggle

if TYPE_CHECKING:
    from lipsync_studio.ui.main_window import MainWindow

logger = logging.getLogger(__name__)

NO_OUTPUT = "no output sound device: playback is off (files still convert, render and export)"
NO_INPUT = "no input sound device: recording is off (connect a microphone, then Playback > Refresh devices)"


class PlaybackController(QObject):
    """Plays the window's clip from the playhead and moves the playhead with the audio clock.

    Parameters
    ----------
    window : the main window whose clip (``window.audio``), state and controls this drives
    """

    def __init__(self, window: MainWindow) -> None:
        super().__init__(window)
        self.window = window
        self.player: Player | None = None
        self._time_text = ""
        c = window.controls
        c.play_button.toggled.connect(self._play_toggled)
        c.output_device.currentTextChanged.connect(self._output_device)
        c.input_device.currentTextChanged.connect(lambda name: setattr(window.state, "input_device", name))

    def refresh_devices(self, *, rescan: bool = False) -> None:
        """Fill the device pickers; with ``rescan``, ask PortAudio to look again first (only
        while nothing plays or records, since that restarts PortAudio)."""
        w = self.window
        try:
            if rescan:
                if w.recording.recorder is not None or (self.player is not None and self.player.playing):
                    w.show_error("stop playback and recording before refreshing the devices")
                    return
                if self.player is not None:
                    self.player.close()
                    self.player = None
                rescan_devices()
            outputs = [d.name for d in list_devices("output")]
            inputs = [d.name for d in list_devices("input")]
        except AudioDeviceError as exc:
            outputs, inputs = [], []
            w.show_error(f"{exc}; playback and recording are off")
        c = w.controls
        saved_out, saved_in = w.settings.devices()
        c.set_devices(outputs, inputs, saved_out, saved_in)
        w.state.output_device = c.output_device.currentText()
        w.state.input_device = c.input_device.currentText()
        c.play_button.setEnabled(bool(outputs))
        c.play_button.setToolTip("" if outputs else NO_OUTPUT)
        c.record_button.setEnabled(bool(inputs))
        c.record_button.setToolTip("" if inputs else NO_INPUT)
        if w.recording.recorder is None:
            c.latency.setText("" if inputs else NO_INPUT)
        missing = [text for text, found in ((NO_OUTPUT, outputs), (NO_INPUT, inputs)) if not found]
        if missing:
            w.statusBar().showMessage("; ".join(missing), 15000)
            logger.warning("%s", "; ".join(missing))

    def _output_device(self, name: str) -> None:
        self.window.state.output_device = name
        if self.player is not None:
            playing = self.player.playing
            self.forget_player()
            if playing:
                self.play()

    def _play_toggled(self, on: bool) -> None:
        if on:
            self.play()
        else:
            self.stop()

    def play(self) -> bool:
        """Play the clip from the playhead; False (with a message) if there is no device."""
        w, state = self.window, self.window.state
        if w.audio is None:
            w.show_error("open an audio file first")
            self._set_play_button(False)
            return False
        try:
            if self.player is None:
                self.player = Player(
                    w.audio.samples,
                    w.audio.sample_rate,
                    device=state.output_device or None,
                    loop=state.loop,
                )
            self.player.loop = state.loop
            if self.player.finished or state.position >= self.player.duration - 1e-3:
                state.set_position(0.0)
            self.player.seek(state.position)
            self.player.start()
        except (AudioDeviceError, LipsyncError) as exc:
            w.show_error(str(exc))
            self._set_play_button(False)
            return False
        self._set_play_button(True)
        return True

    def stop(self) -> None:
        """Pause; the playhead stays where the audio clock got to."""
        if self.player is not None:
            self.player.stop()
            self.window.state.set_position(self.player.position_seconds())
        self._set_play_button(False)

    def forget_player(self) -> None:
        """Stop and drop the player (another clip or device is next)."""
        self.stop()
        self.player = None

    def keep_player_for(self, samples: np.ndarray) -> None:
        """Drop the player unless it already plays ``samples`` (a clip converted again)."""
        if self.player is None or self.player.samples is not samples:
            self.forget_player()

    def _set_play_button(self, on: bool) -> None:
        show_toggle(self.window.controls.play_button, on=on, on_text="Pause", off_text="Play")

    def seek(self, seconds: float) -> None:
        audio = self.window.audio
        duration = audio.seconds if audio is not None else 0.0
        t = float(np.clip(seconds, 0.0, max(duration, 0.0)))
        if self.player is not None:
            self.player.seek(t)
        self.window.state.set_position(t)

    def tick(self) -> None:
        """One turn of the window's clock: follow the audio clock, or notice the device is gone."""
        w, player = self.window, self.player
        if player is not None and player.device_lost:
            self.forget_player()
            w.show_error(
                f"playback stopped: the output device {player.device.name!r} went away; "
                "pick another output or use Playback > Refresh devices"
            )
        elif player is not None and player.playing:
            w.state.set_position(player.position_seconds())
        elif player is not None and w.controls.play_button.isChecked() and player.finished:
            self.stop()
            w.state.set_position(player.duration)
        duration = w.audio.seconds if w.audio is not None else 0.0
        text = f"{w.state.position:.2f} / {duration:.2f} s"
        if text != self._time_text:
            self._time_text = text
            w.controls.time_label.setText(text)
