"""The Stream panel: the head's weights, live, to another app (VMC over OSC, or Live Link Face).

While recording it sends the live causal conversion, straight from the live worker's thread;
while a file plays it sends the frame at the playhead on each tick of the audio clock, so an
avatar in VSeeFace, VNyan or Unreal lip-syncs to the sound. The senders themselves
(``lipsync_studio.io.live_out``) queue each frame and send from a thread of their own, and the
sender is opened (which resolves the host name) on a short-lived thread: nothing here waits on
the network on the GUI thread. A host that does not resolve or a bad port is one line in the
panel, and the stream turns itself off.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, QSettings, Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QFormLayout,
    QGroupBox,
    QLabel,
    QLineEdit,
    QPushButton,
    QSpinBox,
    QWidget,
)

from lipsync_studio.errors import LipsyncError
from lipsync_studio.io.live_out import CASINGS, DEFAULT_PORTS, LiveSender, StreamTarget, open_sender
from lipsync_studio.ui.microphone import RECORDING
from lipsync_studio.ui.settings import Settings
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.toggles import show_toggle
from lipsync_studio.ui.workers import LiveWorker

logger = logging.getLogger(__name__)

PROTOCOLS: dict[str, str] = {"VMC (OSC)": "vmc", "Live Link Face": "livelink"}
"""Protocol as the panel names it -> ``StreamTarget.protocol``."""
STATUS_MS = 1000
"""How often the status line counts packets."""


class StreamPanel(QGroupBox):
    """The Stream box of the controls: protocol, host, port, subject (Live Link) or casing
    (VMC), the on/off button and a status line. Fields only; ``StreamController`` acts on them.

    Signals
    -------
    targetEdited() : a field changed (the controller reopens a running stream)
    """

    targetEdited = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__("Stream", parent)
        form = QFormLayout(self)
        form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
        self.form = form
        self.protocol = QComboBox()
        self.protocol.addItems(list(PROTOCOLS))
        self.protocol.setToolTip(
            "VMC: OSC blendshape messages (VSeeFace, VNyan, Warudo, VMagicMirror); "
            "Live Link Face: Unreal's ARKit face source"
        )
        self.host = QLineEdit("127.0.0.1")
        self.host.setToolTip("The computer the receiving app runs on (name or address)")
        self.port = QSpinBox()
        self.port.setRange(1, 65535)
        self.port.setValue(DEFAULT_PORTS["vmc"])
        self.subject = QLineEdit("LipsyncStudio")
        self.subject.setToolTip("The Live Link subject name Unreal lists")
        self.casing = QComboBox()
        self.casing.addItems(list(CASINGS))
        self.casing.setToolTip(
            "How the ARKit names are spelt: jawOpen, JawOpen or jawopen (receivers differ)"
        )
        self.on_button = QPushButton("Start streaming")
        self.on_button.setCheckable(True)
        self.status = QLabel("not streaming")
        self.status.setWordWrap(True)
        form.addRow("Protocol", self.protocol)
        form.addRow("Host", self.host)
        form.addRow("Port", self.port)
        form.addRow("Subject", self.subject)
        form.addRow("Casing", self.casing)
        form.addRow(self.on_button)
        form.addRow(self.status)
        self.protocol.currentTextChanged.connect(self._protocol_changed)
        self.host.editingFinished.connect(self.targetEdited)
        self.port.editingFinished.connect(self.targetEdited)
        self.subject.editingFinished.connect(self.targetEdited)
        self.casing.currentTextChanged.connect(lambda _: self.targetEdited.emit())
        self._show_rows()

    @property
    def protocol_name(self) -> str:
        """``"vmc"`` or ``"livelink"``."""
        return PROTOCOLS[self.protocol.currentText()]

    def set_protocol(self, protocol: str) -> None:
        """Show ``protocol`` (``"vmc"`` or ``"livelink"``) without moving the port."""
        for text, name in PROTOCOLS.items():
            if name == protocol:
                self.protocol.blockSignals(True)
                self.protocol.setCurrentText(text)
                self.protocol.blockSignals(False)
        self._show_rows()

    def _protocol_changed(self, _text: str) -> None:
        # Each protocol has its own well-known port; a port typed for one rarely suits the other.
        self.port.setValue(DEFAULT_PORTS[self.protocol_name])
        self._show_rows()
        self.targetEdited.emit()

    def _show_rows(self) -> None:
        livelink = self.protocol_name == "livelink"
        self.form.setRowVisible(self.subject, livelink)
        self.form.setRowVisible(self.casing, not livelink)

    def target(self) -> StreamTarget:
        """The fields as a ``StreamTarget``; raises a LipsyncError for values it refuses."""
        return StreamTarget(
            protocol=self.protocol_name,
            host=self.host.text().strip(),
            port=int(self.port.value()),
            casing=self.casing.currentText(),
            subject=self.subject.text().strip() or "LipsyncStudio",
        )

    def show_status(self, text: str, *, error: bool = False) -> None:
        self.status.setStyleSheet("color: #c0392b;" if error else "")
        self.status.setText(text)


def load_stream_settings(q: QSettings, panel: StreamPanel) -> None:
    """Fill ``panel`` with the target saved by ``save_stream_settings`` (nothing saved: defaults)."""
    value: Any = q.value
    protocol = str(value("stream/protocol", "vmc") or "vmc")
    panel.set_protocol(protocol if protocol in DEFAULT_PORTS else "vmc")
    panel.host.setText(str(value("stream/host", "127.0.0.1") or "127.0.0.1"))
    try:
        port = int(value("stream/port", DEFAULT_PORTS[panel.protocol_name]))
    except (TypeError, ValueError):
        port = DEFAULT_PORTS[panel.protocol_name]
    panel.port.setValue(port if 1 <= port <= 65535 else DEFAULT_PORTS[panel.protocol_name])
    panel.subject.setText(str(value("stream/subject", "LipsyncStudio") or "LipsyncStudio"))
    casing = str(value("stream/casing", "arkit") or "arkit")
    panel.casing.setCurrentText(casing if casing in CASINGS else "arkit")


def save_stream_settings(q: QSettings, panel: StreamPanel) -> None:
    for key, v in (
        ("protocol", panel.protocol_name),
        ("host", panel.host.text().strip()),
        ("port", int(panel.port.value())),
        ("subject", panel.subject.text().strip()),
        ("casing", panel.casing.currentText()),
    ):
        q.setValue(f"stream/{key}", v)


class StreamController(QObject):
    """Opens and closes the sender for the Stream panel and feeds it frames.

    Parameters
    ----------
    state : the app state: the head's channels, the playhead, the results, what plays or records
    panel : the Stream box
    settings : where the target is remembered

    Signals
    -------
    opened(int, object) : attempt number, the LiveSender (from the opener thread)
    openFailed(int, str) : attempt number, the reason (from the opener thread)
    """

    opened = Signal(int, object)
    openFailed = Signal(int, str)

    def __init__(
        self, state: AppState, panel: StreamPanel, settings: Settings, parent: QObject | None = None
    ) -> None:
        super().__init__(parent)
        self.state, self.panel, self.settings = state, panel, settings
        self.live_sender: LiveSender | None = None
        """The open sender; read from the live worker's thread, replaced only here."""
        self.failure = ""
        self._attempt = 0
        self._last_count: tuple[float, int] | None = None
        self._live_frame_seconds = 0.01
        load_stream_settings(settings.q, self.panel)
        self.panel.on_button.toggled.connect(self._toggled)
        self.panel.targetEdited.connect(self._target_edited)
        self.opened.connect(self._opened)
        self.openFailed.connect(self._open_failed)
        state.pipelineChanged.connect(self._pipeline_loaded)
        state.positionChanged.connect(self._playhead)
        self.status_timer = QTimer(self)
        self.status_timer.setInterval(STATUS_MS)
        self.status_timer.timeout.connect(self._show_status)

    # -- on, off, and the target ---------------------------------------------------------------
    @property
    def streaming(self) -> bool:
        return self.live_sender is not None

    def start(self) -> None:
        """Open a sender for the panel's target on a thread; ``opened`` or ``openFailed`` follow."""
        save_stream_settings(self.settings.q, self.panel)
        pipeline = self.state.pipeline
        if pipeline is None:
            self._refuse("the model is still loading; start streaming once it is loaded")
            return
        try:
            target = self.panel.target()
        except LipsyncError as exc:
            self._refuse(str(exc))
            return
        self._attempt += 1
        attempt, names = self._attempt, tuple(pipeline.names)
        self.panel.show_status(f"opening {target.protocol} to {target.host}…")
        self._set_button(True)
        threading.Thread(
            target=self._open, args=(attempt, target, names), name="lipsync-stream-open", daemon=True
        ).start()

    def _open(self, attempt: int, target: StreamTarget, names: tuple[str, ...]) -> None:
        # A host name can take seconds to resolve (or to fail to): never on the GUI thread.
        try:
            sender = open_sender(target, channel_names=names)
        except LipsyncError as exc:
            self.openFailed.emit(attempt, str(exc))
            return
        except Exception as exc:  # noqa: BLE001 - shown in the panel, logged with traceback
            logger.exception("opening the stream failed")
            self.openFailed.emit(attempt, f"could not open the stream: {exc!r}")
            return
        self.opened.emit(attempt, sender)

    def _opened(self, attempt: int, sender: LiveSender) -> None:
        if attempt != self._attempt or not self.panel.on_button.isChecked():
            _close_later(sender)  # turned off or retargeted while it opened
            return
        self.stop(keep_button=True)
        self.live_sender = sender
        self.failure = ""
        self._live_frame_seconds = 0.01
        self._last_count = (time.monotonic(), sender.packets_sent)
        self.status_timer.start()
        self.panel.show_status(f"streaming to {sender.target_text}")
        logger.info("streaming to %s", sender.target_text)

    def _open_failed(self, attempt: int, message: str) -> None:
        if attempt == self._attempt:
            self._refuse(message)

    def _refuse(self, message: str) -> None:
        """One line in the panel, the stream off; the log keeps it too."""
        self.failure = message
        logger.warning("stream: %s", message)
        self.stop()
        self.panel.show_status(f"{message}; streaming is off", error=True)

    def stop(self, *, keep_button: bool = False) -> None:
        """Close the sender (on a thread: its last packets drain there) and say so."""
        sender, self.live_sender = self.live_sender, None
        self.status_timer.stop()
        if sender is not None:
            _close_later(sender)
            self.panel.show_status(
                f"stopped: {sender.frames_sent} frames sent to {sender.target_text}, "
                f"{sender.frames_dropped} dropped"
            )
        if not keep_button:
            self._attempt += 1
            self._set_button(False)

    def _toggled(self, on: bool) -> None:
        if on and self.live_sender is None:
            self.start()
        elif not on:
            self.stop()

    def _target_edited(self) -> None:
        save_stream_settings(self.settings.q, self.panel)
        if self.panel.on_button.isChecked():
            self.start()

    def _pipeline_loaded(self) -> None:
        # Another head has other channels: the sender's names must follow.
        if self.panel.on_button.isChecked():
            self.start()

    def _set_button(self, on: bool) -> None:
        show_toggle(self.panel.on_button, on=on, on_text="Stop streaming", off_text="Start streaming")

    def shutdown(self) -> None:
        sender, self.live_sender = self.live_sender, None
        self.status_timer.stop()
        self._attempt += 1
        if sender is not None:
            sender.close()
        save_stream_settings(self.settings.q, self.panel)

    # -- frames --------------------------------------------------------------------------------
    def follow_live(self, worker: LiveWorker) -> None:
        """Send each live frame of ``worker`` from the worker's own thread, as it is made.

        A direct connection: a queued one would wait for the GUI thread's next turn, which is
        up to a paint late on a software rasteriser.
        """
        fc = self.state.pipeline.model.feature_config if self.state.pipeline is not None else None
        self._live_frame_seconds = fc.hop_length / fc.sample_rate if fc is not None else 0.01
        worker.frames.connect(
            lambda weights, _ms: self.send_live(weights, worker.frames_converted),
            Qt.ConnectionType.DirectConnection,
        )

    def send_live(self, weights: np.ndarray, frames_converted: int) -> None:
        """Any thread: frame ``frames_converted - 1`` of the live conversion [shape=(J,)]."""
        sender = self.live_sender
        if sender is not None:
            sender.send(weights, frame_time=max(frames_converted - 1, 0) * self._live_frame_seconds)

    def _playhead(self, seconds: float) -> None:
        state, sender = self.state, self.live_sender
        if sender is None or state.microphone.user is RECORDING or not state.playing:
            return
        results = state.results
        weights = results.weights.get(state.method) if results is not None else None
        if weights is None or len(weights) == 0:
            return
        sender.send(weights[state.frame_index(seconds)], frame_time=seconds)

    def _show_status(self) -> None:
        sender, last = self.live_sender, self._last_count
        if sender is None or last is None:
            return
        now, packets = time.monotonic(), sender.packets_sent
        rate = (packets - last[1]) / max(now - last[0], 1e-6)
        self._last_count = (now, packets)
        self.panel.show_status(
            f"{rate:.0f} packets/s to {sender.target_text} · {sender.frames_sent} frames sent, "
            f"{sender.frames_dropped} dropped"
        )


def _close_later(sender: LiveSender) -> None:
    """Close ``sender`` on a thread: closing drains its queue, which must not hold the GUI."""
    threading.Thread(target=sender.close, name="lipsync-stream-close", daemon=True).start()
