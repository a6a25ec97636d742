"""The main window's export dialog (``ExportDialog`` and ``MainWindow.export_dialog``), under
Xvfb (xcb) with a private PulseAudio null sink, driven through its own widgets: what it writes
for the formats, rate and method picked, on the small real-data model's conversion of a GRID
utterance; cancel, an empty name, nothing converted yet, and a missing or read-only folder.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from desktop_env import new_window, open_and_wait
from gui_dialog_helpers import WAIT_MS
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QApplication, QDialogButtonBox
from pytestqt.qtbot import QtBot

from lipsync_studio.errors import LipsyncError
from lipsync_studio.io.export import read_csv
from lipsync_studio.ui.export import ExportDialog
from lipsync_studio.ui.main_window import MainWindow

pytestmark = pytest.mark.usefixtures("desktop")


@pytest.fixture(scope="module")
def converted_window(
    qapp: QApplication,
    request: pytest.FixtureRequest,
    model_file: Path,
    utterances: list[Path],
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[MainWindow]:
    """One window with a converted clip, shared by the tests that only export from it."""
    qtbot = QtBot(request)
    w: MainWindow = new_window(qtbot, model_file, tmp_path_factory.mktemp("converted"), timeout_ms=WAIT_MS)
    open_and_wait(qtbot, w, utterances[0], timeout_ms=WAIT_MS)
    yield w
    w.close()
    w.deleteLater()


def listing(folder: Path) -> set[str]:
    """Every name in ``folder``, hidden temporaries included."""
    return {p.name for p in folder.iterdir()}


class ExportDriver:
    """Acts on the next ExportDialog from inside its own modal event loop (``exec``).

    A timer polls for the dialog while ``exec`` runs; ``act`` then uses the dialog's widgets
    and presses one of its buttons. If ``act`` fails, the dialog is rejected (so ``exec``
    returns) and the failure is raised when the ``with`` block ends.
    """

    def __init__(self, act: Callable[[ExportDialog], None]) -> None:
        self.act = act
        self.seen: ExportDialog | None = None
        self.error: BaseException | None = None
        self.timer = QTimer()
        self.timer.setInterval(10)
        self.timer.timeout.connect(self._poll)

    def __enter__(self) -> ExportDriver:
        self.timer.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.timer.stop()
        if self.error is not None:
            raise self.error

    def _poll(self) -> None:
        dialog = QApplication.activeModalWidget()
        if not isinstance(dialog, ExportDialog) or not dialog.isVisible():
            return
        self.timer.stop()
        self.seen = dialog
        try:
            self.act(dialog)
        except BaseException as exc:  # re-raised in __exit__, once exec has returned
            self.error = exc
            dialog.reject()


def press(dialog: ExportDialog, button: QDialogButtonBox.StandardButton) -> None:
    box = dialog.findChild(QDialogButtonBox)
    assert box is not None
    box.button(button).click()


def fill(stem: Path, formats: tuple[str, ...], rate: str, method: str) -> Callable[[ExportDialog], None]:
    """Type the stem, tick exactly ``formats``, pick rate and method, and press OK."""

    def act(dialog: ExportDialog) -> None:
        dialog.stem.setText(str(stem))
        for name, box in dialog.formats.items():
            box.setChecked(name in formats)
        assert dialog.rate.findText(rate) >= 0, f"no rate {rate} in the dialog"
        dialog.rate.setCurrentText(rate)
        assert dialog.methods.findText(method) >= 0, f"no method {method} in the dialog"
        dialog.methods.setCurrentText(method)
        press(dialog, QDialogButtonBox.StandardButton.Ok)

    return act


def test_export_dialog_writes_the_formats_rate_and_method_picked(
    qtbot: QtBot, converted_window: MainWindow, tmp_path: Path
) -> None:
    w = converted_window
    assert w.state.audio is not None and w.state.pipeline is not None
    errors = len(w.feedback.errors)
    stem = tmp_path / "take"
    # The files are written on a thread: the window says when (exportFinished).
    with ExportDriver(fill(stem, ("json", "fbx", "gltf", "csv"), "24", "conventional")) as driver:
        with qtbot.waitSignal(w.exporter.finished, timeout=WAIT_MS) as finished:
            w.exporter.open_dialog()
    assert driver.seen is not None
    assert finished.args is not None and finished.args[1] == "" and len(finished.args[0]) == 4
    assert w.feedback.errors[errors:] == []
    names = {"take.json", "take.fbx", "take.glb", "take.csv"}
    assert listing(tmp_path) == names  # and no temporaries left behind
    assert all((tmp_path / n).stat().st_size > 0 for n in names)
    assert "wrote" in w.statusBar().currentMessage()

    doc = json.loads((tmp_path / "take.json").read_text(encoding="utf-8"))
    assert doc["format"] == "lipsync-studio.weights" and doc["version"] == 1
    assert doc["fps"] == 24.0 and doc["params"]["method"] == "conventional"
    assert doc["names"] == list(w.state.pipeline.names)
    weights = np.asarray(doc["weights"])
    seconds = w.state.audio.seconds
    assert doc["audio"]["seconds"] == pytest.approx(seconds, abs=1e-6)
    # One frame per 1/24 s of the clip, the last one inside it.
    n = len(weights)
    assert n == pytest.approx(seconds * 24, abs=1.0) and (n - 1) / 24 < seconds
    # What `lipsync convert --fps 24 --method conventional` gives with the window's settings:
    # the clip converted and solved at 24 fps, not the 100 fps weights interpolated.
    config = dataclasses.replace(w.state.convert_config, method="conventional", fps=24.0)
    expected = w.state.pipeline.convert_file(w.state.audio_path, config).weights
    assert n == len(expected) == round(seconds * 24)
    np.testing.assert_allclose(weights, expected, atol=1e-6)
    assert not np.allclose(weights, w.exporter.current_track("proposed").weights[: len(weights)])
    # The dialog writes what the window's own export writes for the same settings.
    (direct,) = w.exporter.export(fps=24, method="conventional", json=tmp_path / "direct.json")
    assert direct.read_bytes() == (tmp_path / "take.json").read_bytes()

    assert (tmp_path / "take.fbx").read_bytes()[:20] == b"Kaydara FBX Binary  "
    assert (tmp_path / "take.glb").read_bytes()[:4] == b"glTF"
    csv = read_csv(tmp_path / "take.csv", fps=24)
    assert csv.weights.shape[0] == n


def test_export_dialog_cancel_writes_nothing(converted_window: MainWindow, tmp_path: Path) -> None:
    w = converted_window
    assert w.state.results is not None
    errors, message = len(w.feedback.errors), w.statusBar().currentMessage()
    offered: dict[str, Any] = {}

    def look_then_cancel(dialog: ExportDialog) -> None:
        offered.update(
            stem=dialog.stem.text(),
            ticked=[f for f, box in dialog.formats.items() if box.isChecked()],
            rate=dialog.rate.currentText(),
            methods=[dialog.methods.itemText(i) for i in range(dialog.methods.count())],
            method=dialog.methods.currentText(),
        )
        dialog.stem.setText(str(tmp_path / "take"))
        for box in dialog.formats.values():
            box.setChecked(True)
        press(dialog, QDialogButtonBox.StandardButton.Cancel)

    with ExportDriver(look_then_cancel) as driver:
        w.exporter.open_dialog()
    assert driver.seen is not None
    assert listing(tmp_path) == set()
    assert w.feedback.errors[errors:] == [] and w.statusBar().currentMessage() == message
    # What the dialog offered: beside the clip, JSON, the clip's rate, every converted method.
    assert offered["stem"] == str(Path(w.state.audio_path).with_suffix(""))
    assert offered["ticked"] == ["json"]
    assert offered["rate"] == f"{w.state.results.fps:g}"
    assert sorted(offered["methods"]) == sorted(m for m in w.state.results.weights if m != "truth")
    assert offered["method"] == w.state.method


def test_export_dialog_with_an_empty_file_name_says_so(
    converted_window: MainWindow, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    w = converted_window
    monkeypatch.chdir(tmp_path)  # where a relative file name would land
    errors = len(w.feedback.errors)

    def clear_the_name(dialog: ExportDialog) -> None:
        dialog.stem.setText("")
        press(dialog, QDialogButtonBox.StandardButton.Ok)

    with ExportDriver(clear_the_name) as driver:
        w.exporter.open_dialog()
    assert driver.seen is not None
    assert len(w.feedback.errors) == errors + 1 and "\n" not in w.feedback.errors[-1]
    assert listing(tmp_path) == set()


def test_export_before_anything_is_converted_says_so(
    window: MainWindow, utterances: list[Path], tmp_path: Path
) -> None:
    never = ExportDriver(fill(tmp_path / "take", ("json",), "30", "proposed"))
    with never:
        window.exporter.open_dialog()
    assert never.seen is None, "no dialog should open with nothing to export"
    assert window.feedback.errors == ["nothing to export yet: open and convert an audio file first"]
    assert window.feedback.errors[-1] in window.statusBar().currentMessage()
    # Opened but not converted yet (the worker's result is not delivered before the event loop
    # runs again): the same, and the window's own export refuses too, writing nothing.
    assert window.loading.open_audio(utterances[0])
    with never:
        window.exporter.open_dialog()
    assert never.seen is None and len(window.feedback.errors) == 2
    assert window.feedback.errors[-1].startswith("nothing to export yet")
    with pytest.raises(LipsyncError, match="nothing to export yet"):
        window.exporter.export(json=tmp_path / "take.json")
    assert not (tmp_path / "take.json").exists()


def refuse_temporaries(monkeypatch: pytest.MonkeyPatch, suffixes: tuple[str, ...]) -> None:
    """The folder refuses new files ending in ``suffixes`` (EROFS): tests run as root, where a
    chmod would not stop the writes."""
    import lipsync_studio.io.atomic as atomic

    real = atomic.tempfile.mkstemp

    def mkstemp(*args: Any, **kwargs: Any) -> tuple[int, str]:
        prefix = str(kwargs.get("prefix", ""))
        if any(prefix.endswith(s + ".") for s in suffixes):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        fd, name = real(*args, **kwargs)
        return int(fd), str(name)

    monkeypatch.setattr(atomic.tempfile, "mkstemp", mkstemp)


REFUSALS: dict[str, tuple[tuple[str, ...], str]] = {
    "missing folder": ((), "does not exist"),
    "read-only folder": ((".json", ".fbx", ".glb", ".csv"), "not writable"),
    "read-only for the last file": ((".csv",), "not writable"),
}
"""How the destination fails: the suffixes whose files it refuses, and what the message says."""


@pytest.mark.parametrize("case", list(REFUSALS))
def test_export_to_a_missing_or_read_only_folder_says_so_and_leaves_no_file(
    qtbot: QtBot,
    converted_window: MainWindow,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    case: str,
) -> None:
    refused, reason = REFUSALS[case]
    w = converted_window
    folder = tmp_path / "missing" if case == "missing folder" else tmp_path
    previous = b'{"an earlier export": true}'
    if case != "missing folder":
        (tmp_path / "take.json").write_bytes(previous)
        refuse_temporaries(monkeypatch, refused)
    errors = len(w.feedback.errors)
    with ExportDriver(fill(folder / "take", ("json", "fbx", "gltf", "csv"), "30", "proposed")) as driver:
        with qtbot.waitSignal(w.exporter.finished, timeout=WAIT_MS) as finished:
            w.exporter.open_dialog()
    assert driver.seen is not None
    assert finished.args is not None and finished.args[0] == [] and finished.args[1]
    assert len(w.feedback.errors) == errors + 1
    message = w.feedback.errors[-1]
    assert "\n" not in message and reason in message and str(folder) in message, message
    if case == "missing folder":
        assert listing(tmp_path) == set()
    else:
        # Nothing new, no temporaries; the earlier export is as it was.
        assert listing(tmp_path) == {"take.json"}
        assert (tmp_path / "take.json").read_bytes() == previous
