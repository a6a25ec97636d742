"""The input device has one user at a time: whoever records from it asks here first.

Recording a take and calibrating to 20 s of the microphone both open a ``Recorder`` on the input
device; two at once would each get half of what it hears, or fail on a device opened twice. The
app state holds one ``Microphone``; a controller ``request``s it before it opens a recorder and
``release``s it when the recorder is stopped, and a refusal says who has it and how to free it.
"""

from __future__ import annotations

from dataclasses import dataclass

from PySide6.QtCore import QObject, Signal


@dataclass(frozen=True)
class MicrophoneUse:
    """What the microphone is in use for, as a refusal names it, and how the user frees it."""

    doing: str
    to_free: str


RECORDING = MicrophoneUse("recording", "stop the recording first")
"""A take recorded and converted live (the head shows the live frames)."""
CALIBRATING = MicrophoneUse("calibrating the voice", "wait for it or cancel it first")
"""A voice calibration listening to the microphone."""


class Microphone(QObject):
    """The one owner of the input device.

    Signals
    -------
    userChanged(object) : the ``MicrophoneUse`` that has the device now, or None when it is free
    """

    userChanged = Signal(object)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._user: MicrophoneUse | None = None

    @property
    def user(self) -> MicrophoneUse | None:
        """What has the device now; None when it is free."""
        return self._user

    def request(self, use: MicrophoneUse) -> str:
        """Take the device for ``use``: "" when granted (or ``use`` has it already), else the
        refusal, a message saying what has it and what to do."""
        if self._user is not None and self._user != use:
            return f"the microphone is busy ({self._user.doing}); {self._user.to_free}"
        if self._user is None:
            self._user = use
            self.userChanged.emit(use)
        return ""

    def release(self, use: MicrophoneUse) -> None:
        """``use`` is done with the device (nothing happens if another use has it)."""
        if self._user == use:
            self._user = None
            self.userChanged.emit(None)
