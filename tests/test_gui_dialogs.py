"""The main window's dialogs and drops, under Xvfb (xcb) with a private PulseAudio null sink.

Covers what ``test_gui.py`` leaves out: the export dialog (``ExportDialog`` and
``MainWindow.export_dialog``) driven through its own widgets, the model and head pickers
(``MainWindow.choose_model``, ``choose_head``) with good, corrupt and cancelled choices, and
files dropped on the window and on the native GL head area (``HeadSurface``). Everything runs
on GRID utterances, the small real-data model, the bundled model and the shared ICT-FaceKit head.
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
from PySide6.QtCore import QMimeData, QObject, QPoint, QPointF, Qt, QTimer, QUrl
from PySide6.QtGui import QDragEnterEvent, QDropEvent, QImage
from PySide6.QtWidgets import QApplication, QDialogButtonBox, QWidget
from pytestqt.exceptions import format_captured_exceptions
from pytestqt.qtbot import QtBot
from shared_data import require_shared

from lipsync_studio.data.heads import load_head
from lipsync_studio.errors import LipsyncError
from lipsync_studio.io.export import read_csv
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.resources import default_model_path
from lipsync_studio.ui import loading
from lipsync_studio.ui.export import ExportDialog
from lipsync_studio.ui.main_window import MainWindow
from lipsync_studio.ui.workers import convert_clip

WAIT_MS = 60000
"""Generous: the machine may be busy with other work while a clip converts."""

pytestmark = pytest.mark.usefixtures("desktop")


@pytest.fixture(scope="session")
def utterances(grid_utts: Path, grid_names: list[str]) -> list[Path]:
    """Three corpus utterances the small model did not train on."""
    paths = [grid_utts / f"{name}.wav" for name in grid_names[200:203]]
    assert all(p.is_file() for p in paths)
    return paths


@pytest.fixture(scope="session")
def ict_head() -> Path:
    """The ICT-FaceKit head as the shared data holds it (its npz, which ``load_head`` reads)."""
    return require_shared("ict_facekit", "ict_facekit_expressions.npz")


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


def one_line_naming(text: str, path: Path) -> None:
    assert "\n" not in text and str(path) in text, text


# ---------------------------------------------------------------------------------------------
# export dialog
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# model picker
# ---------------------------------------------------------------------------------------------


def pick_file(monkeypatch: pytest.MonkeyPatch, path: Path | str) -> list[str]:
    """Make the window's QFileDialog.getOpenFileName return ``path``; returns the captions asked."""
    asked: list[str] = []

    def get_open_file_name(parent: QWidget, caption: str, *args: object) -> tuple[str, str]:
        asked.append(caption)
        return str(path), ""

    monkeypatch.setattr(loading.QFileDialog, "getOpenFileName", get_open_file_name)
    return asked


def converted_or_failed(qtbot: QtBot, window: MainWindow, act: Callable[[], None]) -> None:
    """Do ``act`` and wait until its results are drawn or an error is shown, whichever comes."""
    drawn: list[bool] = []

    def on_drawn() -> None:
        drawn.append(True)

    errors = len(window.feedback.errors)
    window.display.resultsDrawn.connect(on_drawn)
    try:
        act()
        qtbot.waitUntil(lambda: bool(drawn) or len(window.feedback.errors) > errors, timeout=WAIT_MS)
    finally:
        window.display.resultsDrawn.disconnect(on_drawn)


@pytest.mark.parametrize(
    ("start", "history"),
    [
        ("small", 3),
        ("bundled", 5),
        ("bundled", 11),
    ],
)
def test_choosing_a_model_reloads_the_pipeline_and_converts_the_clip_again(
    qtbot: QtBot,
    make_window: Callable[[Path], MainWindow],
    model_file: Path,
    utterances: list[Path],
    monkeypatch: pytest.MonkeyPatch,
    start: str,
    history: int,
) -> None:
    """From the small model to the bundled one or back, with the L the user picked first: one
    both models have, or (the bundled model's own L=11) one the small model lacks."""
    first, chosen = (
        (model_file, default_model_path()) if start == "small" else (default_model_path(), model_file)
    )
    w = make_window(first)
    open_and_wait(qtbot, w, utterances[0])
    if history != w.state.history:
        with qtbot.waitSignal(w.display.resultsDrawn, timeout=WAIT_MS):
            w.training.choose(str(history))
    assert w.state.history == history
    assert w.state.pipeline is not None and w.state.results is not None
    before = w.state.results.weights["proposed"].copy()
    head = w.state.pipeline.head
    asked = pick_file(monkeypatch, chosen)
    converted_or_failed(qtbot, w, w.loading.choose_model)
    assert asked == ["Open a model"]
    assert w.feedback.errors == []
    assert w.state.pipeline.model_path == str(chosen)
    label = w.controls.model.model_label.text()
    histories = ", ".join(map(str, w.state.pipeline.model.histories))
    assert label.startswith(chosen.name) and f"L in {histories}" in label, label
    # The head stays; the clip was converted again, by the chosen model.
    assert (
        w.state.pipeline.head is not None and head is not None and w.state.pipeline.head.source == head.source
    )
    assert w.state.audio_path == str(utterances[0]) and w.state.audio is not None
    assert w.state.results is not None
    after = w.state.results.weights["proposed"]
    expected = convert_clip(Pipeline.load(chosen, head.source), w.state.audio, w.state.convert_config)
    np.testing.assert_allclose(after, expected.weights["proposed"], atol=1e-9)
    assert after.shape == before.shape and not np.allclose(after, before)


def random_bytes(path: Path, rng: np.random.Generator, n: int = 4096) -> Path:
    path.write_bytes(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
    return path


@pytest.mark.parametrize("fault", ["random bytes", "truncated"])
def test_a_corrupt_model_says_so_in_one_line_and_keeps_the_pipeline(
    qtbot: QtBot,
    window: MainWindow,
    model_file: Path,
    utterances: list[Path],
    tmp_path: Path,
    rng: np.random.Generator,
    monkeypatch: pytest.MonkeyPatch,
    fault: str,
) -> None:
    bad = tmp_path / "bad.npz"
    if fault == "random bytes":
        random_bytes(bad, rng)
    else:
        data = model_file.read_bytes()
        bad.write_bytes(data[: len(data) // 2])
    open_and_wait(qtbot, window, utterances[0])
    pipeline, label = window.state.pipeline, window.controls.model.model_label.text()
    generation = window.conversion.generation
    pick_file(monkeypatch, bad)
    window.loading.choose_model()
    qtbot.waitUntil(lambda: len(window.feedback.errors) > 0, timeout=WAIT_MS)  # the model loads on a thread
    assert len(window.feedback.errors) == 1
    one_line_naming(window.feedback.errors[0], bad)
    assert window.feedback.errors[0] in window.statusBar().currentMessage()
    assert window.state.pipeline is pipeline and window.controls.model.model_label.text() == label
    assert window.conversion.generation == generation, "nothing should have been converted again"
    # The previous pipeline still converts: another method, the same clip.
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        window.state.set_method("conventional")
    assert window.state.results is not None and "conventional" in window.state.results.weights
    assert len(window.feedback.errors) == 1


@pytest.mark.parametrize("picker", ["choose_model", "choose_head"])
def test_cancelling_a_picker_changes_nothing(
    qtbot: QtBot,
    window: MainWindow,
    utterances: list[Path],
    monkeypatch: pytest.MonkeyPatch,
    picker: str,
) -> None:
    open_and_wait(qtbot, window, utterances[0])
    pipeline, head = window.state.pipeline, window.head_view.head
    labels = window.controls.model.model_label.text(), window.controls.model.head_label.text()
    generation, results = window.conversion.generation, window.state.results
    asked = pick_file(monkeypatch, "")
    getattr(window.loading, picker)()
    qtbot.wait(50)
    assert asked == ["Open a model" if picker == "choose_model" else "Open a head"]
    assert window.state.pipeline is pipeline and window.head_view.head is head
    assert (window.controls.model.model_label.text(), window.controls.model.head_label.text()) == labels
    assert window.conversion.generation == generation and window.state.results is results
    assert window.feedback.errors == []


# ---------------------------------------------------------------------------------------------
# head picker
# ---------------------------------------------------------------------------------------------


def drawn_pixels(image: QImage) -> float:
    """Fraction of pixels that differ from the background (the top-left corner's colour)."""
    assert not image.isNull()
    rgb = image.convertToFormat(QImage.Format.Format_RGB888)
    width, height, stride = rgb.width(), rgb.height(), rgb.bytesPerLine()
    pixels = np.frombuffer(rgb.constBits(), np.uint8, count=stride * height)
    pixels = pixels.reshape(height, stride)[:, : 3 * width].reshape(height, width, 3).astype(int)
    differs = np.abs(pixels - pixels[0, 0]).max(axis=2) > 12
    return float(differs.mean())


@pytest.mark.parametrize(
    "clip_first",
    [
        False,
        True,
    ],
)
def test_choosing_the_ict_head_shows_it_and_converts_onto_it(
    qtbot: QtBot,
    window: MainWindow,
    ict_head: Path,
    utterances: list[Path],
    monkeypatch: pytest.MonkeyPatch,
    clip_first: bool,
) -> None:
    """The head is chosen before a clip is opened, or while one is open."""
    if clip_first:
        open_and_wait(qtbot, window, utterances[0])
    old = window.head_view.head
    assert old is not None
    ict = load_head(ict_head)
    assert (ict.n_vertices, ict.name) != (old.n_vertices, old.name)
    drawn = window.head_view.frames_drawn
    asked = pick_file(monkeypatch, ict_head)
    with qtbot.captureExceptions() as caught:
        if clip_first:
            converted_or_failed(qtbot, window, window.loading.choose_head)
        else:
            window.loading.choose_head()
            open_and_wait(qtbot, window, utterances[0])
    assert not caught, format_captured_exceptions(caught)
    assert asked == ["Open a head"]
    assert window.feedback.errors == []
    head = window.head_view.head
    assert window.state.pipeline is not None and head is not None and head is window.state.pipeline.head
    assert head.name == "ICT-FaceKit" == window.controls.model.head_label.text()
    assert head.n_vertices == ict.n_vertices and head.source == str(ict_head)
    assert window.state.pipeline.names == ict.blendshape_names
    results = window.state.results
    assert results is not None
    assert results.weights["proposed"].shape[1] == ict.n_blendshapes
    assert window.head_view.weights[0].shape == (ict.n_blendshapes,)
    assert window.head_view.frames_drawn > drawn
    assert drawn_pixels(window.head_view.grab_frame()) > 0.05


@pytest.mark.parametrize("fault", ["random bytes", "mismatched arrays"])
def test_a_bad_head_file_says_so_in_one_line_and_the_old_head_stays(
    qtbot: QtBot,
    window: MainWindow,
    utterances: list[Path],
    tmp_path: Path,
    rng: np.random.Generator,
    monkeypatch: pytest.MonkeyPatch,
    fault: str,
) -> None:
    bad = tmp_path / "bad_head.npz"
    if fault == "random bytes":
        random_bytes(bad, rng)
    else:
        assert window.state.pipeline is not None and window.state.pipeline.head is not None
        with np.load(window.state.pipeline.head.source, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["delta_values"] = arrays["delta_values"][:-1]  # one delta fewer than its vertices
        np.savez(bad, **arrays)
    open_and_wait(qtbot, window, utterances[0])
    head, pipeline, label = (
        window.head_view.head,
        window.state.pipeline,
        window.controls.model.head_label.text(),
    )
    pick_file(monkeypatch, bad)
    window.loading.choose_head()
    qtbot.waitUntil(lambda: len(window.feedback.errors) > 0, timeout=WAIT_MS)  # the head loads on a thread
    assert len(window.feedback.errors) == 1
    one_line_naming(window.feedback.errors[0], bad)
    assert window.head_view.head is head and window.state.pipeline is pipeline
    assert window.controls.model.head_label.text() == label
    # The old head still draws the clip.
    drawn = window.head_view.frames_drawn
    window.playback.seek(1.0)
    qtbot.waitUntil(lambda: window.head_view.frames_drawn > drawn, timeout=WAIT_MS)
    assert drawn_pixels(window.head_view.grab_frame()) > 0.05


# ---------------------------------------------------------------------------------------------
# drag and drop
# ---------------------------------------------------------------------------------------------


def drop(target: QObject, paths: list[Path], at: QPoint) -> tuple[bool, bool]:
    """Drag local files over ``target`` and drop them; returns (enter accepted, drop accepted)."""
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(p)) for p in paths])
    actions = Qt.DropAction.CopyAction
    enter = QDragEnterEvent(
        QPointF(at), actions, mime, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier
    )
    QApplication.sendEvent(target, enter)
    dropped = QDropEvent(
        QPointF(at), actions, mime, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier
    )
    QApplication.sendEvent(target, dropped)
    return enter.isAccepted(), dropped.isAccepted()


def test_a_file_dropped_on_the_window_opens_and_converts(
    qtbot: QtBot, window: MainWindow, utterances: list[Path]
) -> None:
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        accepted = drop(window, [utterances[1]], QPoint(window.width() - 50, window.height() // 2))
    assert accepted == (True, True)
    assert window.state.audio_path == str(utterances[1])
    assert window.state.audio is not None and window.state.audio.path == str(utterances[1])
    assert window.state.results is not None and window.state.results.n_frames > 0
    assert window.feedback.errors == []


def test_a_file_dropped_on_the_head_area_opens_and_converts(
    qtbot: QtBot, window: MainWindow, utterances: list[Path]
) -> None:
    surface = window.head_view.surface
    seen: list[list[str]] = []
    surface.filesDropped.connect(seen.append)
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        accepted = drop(surface, [utterances[1]], QPoint(surface.width() // 2, surface.height() // 2))
    assert accepted == (True, True)
    assert seen == [[str(utterances[1])]]
    assert window.state.audio_path == str(utterances[1])
    assert window.state.results is not None and window.state.results.n_frames > 0
    assert window.feedback.errors == []


@pytest.mark.parametrize("where", ["window", "head area"])
def test_several_dropped_files_open_the_first_and_say_the_rest_were_ignored(
    qtbot: QtBot, window: MainWindow, utterances: list[Path], where: str
) -> None:
    target = window if where == "window" else window.head_view.surface
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        drop(target, utterances, QPoint(10, 10))
        message = window.statusBar().currentMessage()
    assert "2 more dropped file(s) ignored" in message and utterances[0].name in message, message
    assert window.state.audio_path == str(utterances[0])
    assert window.settings.recent_files() == [str(utterances[0])]
    assert window.feedback.errors == []


def test_a_dropped_non_audio_file_says_so_and_the_window_keeps_working(
    qtbot: QtBot, window: MainWindow, utterances: list[Path], tmp_path: Path
) -> None:
    fake = tmp_path / "notes.wav"
    fake.write_text("these are meeting notes, not audio\n" * 20, encoding="utf-8")
    drop(window, [fake], QPoint(10, 10))
    qtbot.waitUntil(lambda: len(window.feedback.errors) > 0, timeout=WAIT_MS)
    assert len(window.feedback.errors) == 1
    one_line_naming(window.feedback.errors[0], fake)
    assert window.state.results is None and window.state.audio is None
    # It is neither the window's clip nor a recent file, and Play has nothing to play.
    assert fake.name not in window.windowTitle() and str(fake) not in window.settings.recent_files()
    assert not window.playback.play()
    # A real clip dropped next opens and converts as usual.
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        drop(window, [utterances[0]], QPoint(10, 10))
    assert window.state.audio_path == str(utterances[0]) and window.state.results is not None
    assert utterances[0].name in window.windowTitle()
    assert str(utterances[0]) in window.settings.recent_files()
    assert len(window.feedback.errors) == 2 and window.feedback.errors[1] == "open an audio file first"
