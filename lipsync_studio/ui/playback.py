"""Playback: the player on the output device, the audio clock that moves the playhead, seeking,
looping, and reading the lists of sound devices; ``PlaybackSection`` is its part of the Audio box
(Open…, Play, Loop, the position and the output device)."""

from __future__ import annotations

import logging

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal
from PySide6.QtWidgets import QCheckBox, QComboBox, QLabel, QPushButton, QWidget

from lipsync_studio.errors import AudioDeviceError, LipsyncError
from lipsync_studio.io.audio import Audio
from lipsync_studio.io.audio_device import Player, list_devices, rescan_devices
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.settings import Settings
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.toggles import show_toggle
from lipsync_studio.ui.widgets import button_row, fill_combo, form_on

logger = logging.getLogger(__name__)

CLOCK_MS = 16
"""How often the playhead follows the audio clock while a clip plays: about 60 Hz."""
NO_OUTPUT = "no output sound device: playback is off (files still convert, render and export)"
NO_INPUT = "no input sound device: recording is off (connect a microphone, then Playback > Refresh devices)"


class PlaybackSection(QWidget):
    """Open…, Play and Loop, the position, and the output device.

    Signals
    -------
    openRequested() : Open… was clicked
    playToggled(bool) : Play (True) or Pause (False) was clicked
    """

    openRequested = Signal()
    playToggled = Signal(bool)

    def __init__(self, state: AppState, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.state = state
        self.open_button = QPushButton("Open…")
        self.play_button = QPushButton("Play")
        self.play_button.setCheckable(True)
        self.loop = QCheckBox("Loop")
        self.time_label = QLabel()
        self.output_device = QComboBox()
        self.form = form_on(self)
        self.form.setContentsMargins(0, 0, 0, 0)
        self.form.addRow(button_row(self.open_button, self.play_button, self.loop))
        self.form.addRow("Position", self.time_label)
        self.form.addRow("Output", self.output_device)
        self._time_text = ""
        self.open_button.clicked.connect(self.openRequested)
        self.play_button.toggled.connect(self.playToggled)
        self.loop.toggled.connect(state.set_loop)
        self.output_device.currentTextChanged.connect(state.set_output_device)
        state.loopChanged.connect(self.loop.setChecked)
        state.devicesChanged.connect(self._devices_found)
        state.outputChanged.connect(lambda name: fill_combo(self.output_device, state.outputs, name))
        state.positionChanged.connect(lambda _: self.show_position())
        state.converted.connect(lambda _: self.show_position())
        self.loop.setChecked(state.loop)
        self.show_position()

    def _devices_found(self) -> None:
        s = self.state
        fill_combo(self.output_device, s.outputs, s.output_device)
        self.play_button.setEnabled(bool(s.outputs))
        self.play_button.setToolTip("" if s.outputs else NO_OUTPUT)

    def toggle_play(self) -> None:
        """Play or pause, as a click on Play would (the Space shortcut)."""
        self.play_button.toggle()

    def show_playing(self, on: bool) -> None:
        """Play reads Pause while the clip plays (set without clicking it)."""
        show_toggle(self.play_button, on=on, on_text="Pause", off_text="Play")

    def show_position(self) -> None:
        """The playhead and the clip's length, in seconds."""
        audio = self.state.audio
        text = f"{self.state.position:.2f} / {audio.seconds if audio is not None else 0.0:.2f} s"
        if text != self._time_text:
            self._time_text = text
            self.time_label.setText(text)


class PlaybackController(QObject):
    """Plays the open clip (``state.audio``) from the playhead and moves the playhead with the
    audio clock; reads the sound devices into the state.

    Parameters
    ----------
    state : the app state: the clip, the playhead, the devices and whether it plays
    section : the playback rows of the Audio box
    feedback : where errors and news go
    settings : the devices remembered from the last run
    """

    def __init__(
        self,
        state: AppState,
        section: PlaybackSection,
        feedback: Feedback,
        settings: Settings,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.state, self.section, self.feedback, self.settings = state, section, feedback, settings
        self.player: Player | None = None
        self.clock = QTimer(self)
        self.clock.setInterval(CLOCK_MS)
        self.clock.timeout.connect(self.tick)
        section.playToggled.connect(lambda on: self.play() if on else self.stop())
        state.outputChanged.connect(self._output_changed)
        state.loopChanged.connect(self._loop_changed)
        state.audioChanged.connect(lambda _: self.forget_player())
        state.converted.connect(self._keep_player_for)

    def refresh_devices(self, *, rescan: bool = False) -> None:
        """Read the sound devices into the state; with ``rescan``, ask PortAudio to look again
        first (only while nothing plays or records, since that restarts PortAudio)."""
        try:
            if rescan:
                if self.state.microphone.user is not None or self.state.playing:
                    self.feedback.error("stop playback and recording before refreshing the devices")
                    return
                if self.player is not None:
                    self.player.close()
                    self.player = None
                rescan_devices()
            outputs = [d.name for d in list_devices("output")]
            inputs = [d.name for d in list_devices("input")]
        except AudioDeviceError as exc:
            outputs, inputs = [], []
            self.feedback.error(f"{exc}; playback and recording are off")
        self.state.set_devices(outputs, inputs, preferred=self.settings.devices())
        missing = [text for text, found in ((NO_OUTPUT, outputs), (NO_INPUT, inputs)) if not found]
        if missing:
            self.feedback.status("; ".join(missing), 15000)
            logger.warning("%s", "; ".join(missing))

    def _output_changed(self, _name: str) -> None:
        if self.player is not None:
            playing = self.player.playing
            self.stop()
            self.forget_player()
            if playing:
                self.play()

    def _loop_changed(self, on: bool) -> None:
        if self.player is not None:
            self.player.loop = on

    def play(self) -> bool:
        """Play the clip from the playhead; False (with a message) if there is no device."""
        state, audio = self.state, self.state.audio
        if audio is None:
            self.feedback.error("open an audio file first")
            self.section.show_playing(False)
            return False
        try:
            if self.player is None:
                self.player = Player(
                    audio.samples, audio.sample_rate, device=state.output_device or None, loop=state.loop
                )
            self.player.loop = state.loop
            if self.player.finished or state.position >= self.player.duration - 1e-3:
                state.set_position(0.0)
            self.player.seek(state.position)
            self.player.start()
        except (AudioDeviceError, LipsyncError) as exc:
            self.feedback.error(str(exc))
            self.section.show_playing(False)
            return False
        self.section.show_playing(True)
        state.set_playing(True)
        self.clock.start()
        return True

    def stop(self) -> None:
        """Pause; the playhead stays where the audio clock got to."""
        self.clock.stop()
        self.state.set_playing(False)
        if self.player is not None:
            self.player.stop()
            self.state.set_position(self.player.position_seconds())
        self.section.show_playing(False)

    def forget_player(self) -> None:
        """Stop and drop the player (another clip or device is next); the playhead stays."""
        self.clock.stop()
        self.state.set_playing(False)
        if self.player is not None:
            self.player.stop()
            self.player = None
        self.section.show_playing(False)

    def _keep_player_for(self, audio: Audio) -> None:
        """A conversion arrived: drop the player unless it already plays ``audio``'s samples (the
        clip converted again)."""
        if self.player is None or self.player.samples is not audio.samples:
            self.forget_player()

    def seek(self, seconds: float) -> None:
        audio = self.state.audio
        duration = audio.seconds if audio is not None else 0.0
        t = float(np.clip(seconds, 0.0, max(duration, 0.0)))
        if self.player is not None:
            self.player.seek(t)
        self.state.set_position(t)

    def tick(self) -> None:
        """One turn of the audio clock while playing: follow it, or notice the device is gone."""
        player = self.player
        if player is None:
            self.stop()
        elif player.device_lost:
            self.forget_player()
            self.feedback.error(
                f"playback stopped: the output device {player.device.name!r} went away; "
                "pick another output or use Playback > Refresh devices"
            )
        elif player.playing:
            self.state.set_position(player.position_seconds())
        elif player.finished:
            self.stop()
            self.state.set_position(player.duration)
