"""The main window's model and head pickers (``MainWindow.choose_model``, ``choose_head``), under
Xvfb (xcb) with a private PulseAudio null sink, with good, corrupt and cancelled choices: on GRID
utterances, the small real-data model, the bundled model and the shared ICT-FaceKit head.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from desktop_env import open_and_wait
from gui_dialog_helpers import WAIT_MS, one_line_naming
from PySide6.QtGui import QImage
from PySide6.QtWidgets import QWidget
from pytestqt.exceptions import format_captured_exceptions
from pytestqt.qtbot import QtBot
from shared_data import require_shared

from lipsync_studio.data.heads import load_head
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.resources import default_model_path
from lipsync_studio.ui import loading
from lipsync_studio.ui.main_window import MainWindow
from lipsync_studio.ui.workers import convert_clip

pytestmark = pytest.mark.usefixtures("desktop")


@pytest.fixture(scope="session")
def ict_head() -> Path:
    """The ICT-FaceKit head as the shared data holds it (its npz, which ``load_head`` reads)."""
    return require_shared("ict_facekit", "ict_facekit_expressions.npz")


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
