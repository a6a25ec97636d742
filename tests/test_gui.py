"""The desktop app under Xvfb (xcb) with a private PulseAudio null sink, driven by pytest-qt."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from desktop_env import new_window, open_and_wait

from lipsync_studio.config import SHIPPED_HISTORIES
from lipsync_studio.core.evaluation import rmse

REPO = Path(__file__).resolve().parent.parent


pytestmark = pytest.mark.usefixtures("desktop")


@pytest.fixture(scope="session")
def utterance(grid_utts: Path, grid_names: list[str]) -> Path:
    """A corpus utterance the small model did not train on, with its landmark track beside it."""
    path = grid_utts / f"{grid_names[200]}.wav"
    assert path.with_suffix(".npz").is_file()
    return path


def test_playback_advances_the_playhead_with_the_audio_clock(qtbot, window, utterance: Path) -> None:  # type: ignore[no-untyped-def]
    open_and_wait(qtbot, window, utterance)
    assert window.state.results.has_truth
    assert window.playback.play()
    player = window.playback.player
    qtbot.waitUntil(lambda: window.state.position > 0.3, timeout=10000)
    samples = []
    for _ in range(25):
        qtbot.wait(20)
        samples.append((window.state.position, player.frames_played / player.sample_rate))
    # The playhead is the audio clock: it moves, and never ahead of the frames handed to the device.
    assert samples[-1][0] > samples[0][0] + 0.2
    assert all(pos <= handed + 1e-6 for pos, handed in samples)
    assert abs(window.plots.playhead_seconds() - window.state.position) < 0.1
    window.playback.stop()
    stopped = window.state.position
    qtbot.wait(200)
    assert window.state.position == pytest.approx(stopped)
    # The head shows the frame at the playhead.
    i = window.state.frame_index()
    np.testing.assert_array_equal(
        window.head_view.weights[0], window.state.results.weights[window.state.method][i]
    )


def test_moving_beta_changes_the_weights(qtbot, window, utterance: Path) -> None:  # type: ignore[no-untyped-def]
    open_and_wait(qtbot, window, utterance)
    before = window.state.results.weights["proposed"].copy()
    with qtbot.waitSignal(window.state.resultsChanged, timeout=30000):
        window.controls.conversion.beta.box.setValue(200.0)
    after = window.state.results.weights["proposed"]
    assert window.state.solver.beta == pytest.approx(200.0)
    assert after.shape == before.shape
    assert not np.allclose(after, before)
    # The ridge term of eq. 12 shrinks the weights as beta grows.
    assert np.linalg.norm(after) < np.linalg.norm(before)
    # The PCA trajectories are untouched: only the solver ran.
    assert window.state.results.pca["proposed"].shape[0] == before.shape[0]


def test_mouth_only_shapes_leave_brows_and_lids_at_rest(qtbot, window, utterance: Path) -> None:  # type: ignore[no-untyped-def]
    open_and_wait(qtbot, window, utterance)
    names = list(window.state.pipeline.names)
    upper = [i for i, n in enumerate(names) if n.startswith(("eye", "brow"))]
    mouth = [i for i, n in enumerate(names) if n.startswith(("jaw", "mouth"))]
    with qtbot.waitSignal(window.state.resultsChanged, timeout=30000):
        window.controls.conversion.shapes.setCurrentText("mouth")
    assert window.state.solver.shapes == "mouth"
    for method, weights in window.state.results.weights.items():
        assert np.all(weights[:, upper] == 0.0), method
        assert weights[:, mouth].max() > 0.05, method
    assert window.exporter.current_track().params["shapes"] == "mouth"


@pytest.mark.slow
def test_shipped_L_switches_at_once_and_a_new_L_trains_and_caches(
    qtbot, window, utterance: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    open_and_wait(qtbot, window, utterance)
    shipped = window.state.pipeline.model.histories
    other = next(h for h in shipped if h != window.state.history)
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=60000):
        window.training.choose(str(other))
        assert window.state.history == other and window.training.retrain is None
    shipped_pca = window.state.results.pca["proposed"].copy()
    new = next(h for h in range(2, 40) if h not in shipped and h not in SHIPPED_HISTORIES)
    with qtbot.waitSignal(window.training.trainingDone, timeout=300000) as blocker:
        window.training.choose(str(new))
        assert window.training.retrain is not None and window.controls.conversion.train_row.isVisibleTo(
            window.controls
        )
    assert blocker.args == [new]
    assert window.state.history == new
    assert new in window.state.pipeline.model.histories
    cached = list((tmp_path / "cache").glob(f"*_L{new}.npz"))
    assert len(cached) == 1
    # The clip is converted again with the new L, and the trajectory differs from the shipped L's.
    qtbot.waitUntil(
        lambda: window.conversion.result_generation == window.conversion.generation, timeout=60000
    )
    assert not np.allclose(window.state.results.pca["proposed"], shipped_pca)
    # A fresh pipeline gets the new L from the cache, without training.
    from lipsync_studio.pipeline.pipeline import Pipeline
    from lipsync_studio.pipeline.retrain import ensure_history

    fresh = Pipeline.load(window.state.pipeline.model_path)
    gmm, trained = ensure_history(fresh.model, new, cache_dir=tmp_path / "cache")
    assert not trained
    np.testing.assert_allclose(gmm.means_, window.state.pipeline.model.proposed.principal_gmms[new].means_)


def test_training_a_new_L_can_be_cancelled(qtbot, window, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    window.training.choose("37")
    worker = window.training.retrain
    assert worker is not None
    with qtbot.waitSignal(worker.cancelled, timeout=60000):
        window.training.cancel()
    qtbot.waitUntil(lambda: window.training.retrain is None, timeout=10000)
    assert 37 not in window.state.pipeline.model.histories
    assert not list((tmp_path / "cache").glob("*_L37.npz"))
    assert window.state.history != 37


def test_a_new_L_finds_the_corpus_by_name_in_LIPSYNC_DATA_or_says_what_to_do(
    qtbot, make_window, model_file: Path, grid_utts: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    from lipsync_studio.data.model_corpus import corpus_root
    from lipsync_studio.errors import CorpusError
    from lipsync_studio.io.model_file import load_model, save_model

    # As the bundled model records it: the corpus folder's name only.
    model = load_model(model_file)
    model.meta["corpus"] = grid_utts.name
    named = save_model(model, tmp_path / "named.npz")
    assert corpus_root(model) == grid_utts
    # Another speaker's folder of the same name is not taken for this model's corpus.
    impostor = tmp_path / "impostor"
    (impostor / "other_speaker" / grid_utts.name).mkdir(parents=True)
    (impostor / "other_speaker" / grid_utts.name / "zzzz0a.npz").write_bytes(b"")
    monkeypatch.setenv("LIPSYNC_DATA", str(impostor))
    with pytest.raises(CorpusError, match="holds this model's utterances"):
        corpus_root(model)
    # Without the corpus, choosing a new L says what to do and changes nothing.
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("LIPSYNC_DATA", str(empty))
    w = make_window(named, tmp_path)
    before = w.state.history
    w.training.choose("4")
    qtbot.waitUntil(lambda: w.training.retrain is None, timeout=30000)
    assert any("LIPSYNC_DATA" in e and "not found" in e for e in w.feedback.errors), w.feedback.errors
    assert w.state.history == before and 4 not in w.state.pipeline.model.histories
    assert not list((tmp_path / "cache").glob("*_L4.npz"))


def test_compare_shows_truth_and_metrics(qtbot, window, utterance: Path) -> None:  # type: ignore[no-untyped-def]
    open_and_wait(qtbot, window, utterance)
    window.controls.conversion.compare.setChecked(True)
    qtbot.waitUntil(lambda: len(window.head_view.weights) == 3, timeout=5000)
    assert window.head_view.labels == ["Conventional", "Proposed", "Ground truth"]
    r = window.state.results
    expected = rmse(r.pca["proposed"], r.pca["truth"])
    assert r.metrics["proposed"]["rmse"] == pytest.approx(expected)
    assert f"{expected:.2f}" in window.controls.conversion.metrics.text()
    visible = [c for c in window.plots._pca_curves.values() if c.isVisible()]
    assert len(visible) == 3 * len(window.state.selected_pca)
    # Heads are drawn in Compare mode into a reduced canvas shown whole, magnified: after the
    # playhead moves, every head shows the frame at the playhead, on the screen itself (read
    # back from the X server) and in the app's own grab, and each third of the picture changed.
    surface = window.head_view.surface
    qtbot.waitUntil(lambda: not surface._pending, timeout=5000)
    before = _thirds(_on_screen(window))
    for t in (0.8, 1.0, 1.25):
        window.playback.seek(t)
        qtbot.wait(5)
    qtbot.waitUntil(lambda: not surface._pending, timeout=5000)
    qtbot.wait(100)
    for shown, expected in zip(window.head_view.weights, window.state.frame_weights(), strict=True):
        np.testing.assert_array_equal(shown, expected)
    screen, grabbed = _thirds(_on_screen(window)), _thirds(window.head_view.grab_frame())
    for a, b, c in zip(before, screen, grabbed, strict=True):
        assert (np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 24).mean() > 0.002
        assert np.abs(b.astype(int) - c.astype(int)).mean() < 1.0


def _on_screen(window):  # type: ignore[no-untyped-def]
    """The head view's pixels as the X server has them (what a user sees)."""
    surface = window.head_view.surface
    return window.screen().grabWindow(surface.winId()).toImage()


def _thirds(image) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    """The left, middle and right thirds of a QImage, as RGB arrays."""
    from PySide6.QtGui import QImage

    rgb = image.convertToFormat(QImage.Format.Format_RGB888)
    pixels = np.frombuffer(rgb.constBits(), np.uint8).reshape(rgb.height(), rgb.bytesPerLine())
    pixels = pixels[:, : 3 * rgb.width()].reshape(rgb.height(), rgb.width(), 3)
    w = rgb.width() // 3
    return [pixels[:, k * w : (k + 1) * w].copy() for k in range(3)]


def test_record_from_the_null_sink_monitor_while_playing(
    qtbot, window, utterance: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    open_and_wait(qtbot, window, utterance)
    assert window.controls.recording.record_button.isEnabled()
    window.state.set_input_device("pulse")
    window.state.set_output_device("pulse")
    target = tmp_path / "take.wav"
    assert window.recording.start(target)
    live = window.recording.live_worker
    assert window.playback.play()
    qtbot.waitUntil(
        lambda: window.recording.recorder is not None and window.recording.recorder.level > 0.01,
        timeout=10000,
    )
    start_frames = window.recording.recorder.frames_written
    qtbot.waitUntil(
        lambda: window.recording.recorder.frames_written - start_frames >= 2 * 16000, timeout=15000
    )
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=60000):
        path = window.recording.stop()
    assert path == target
    stats = window.recording.last_recording
    info = sf.info(str(target))
    assert info.samplerate == 16000 and info.frames == stats.frames >= 2 * 16000
    data, _ = sf.read(str(target), dtype="float32")
    assert np.max(np.abs(data)) > 0.01, "nothing was heard from the monitor"
    # Live causal conversion: one frame per 10 ms of what was recorded, less the window still open.
    assert live.frames_converted >= stats.frames // 160 - 3
    assert live.frames_converted > 190
    # Afterwards the recording is the open clip, converted offline.
    assert window.state.audio_path == str(target)
    assert window.state.results.n_frames == pytest.approx(stats.seconds * 100, abs=2)


def test_export_json(qtbot, window, utterance: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from lipsync_studio.io.export import read_track

    open_and_wait(qtbot, window, utterance)
    written = window.exporter.export(json=tmp_path / "out.json")
    assert written == [tmp_path / "out.json"]
    track = read_track(tmp_path / "out.json")
    assert track.names == window.state.pipeline.names
    np.testing.assert_allclose(track.weights, window.state.results.weights["proposed"], atol=1e-5)
    assert track.params["beta"] == window.state.solver.beta


def test_no_widget_or_thread_leaks(qtbot, model_file: Path, utterance: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from PySide6.QtWidgets import QApplication

    before_threads = {t.ident for t in threading.enumerate()}
    before_widgets = set(map(id, QApplication.topLevelWidgets()))
    w = new_window(qtbot, model_file, tmp_path)
    open_and_wait(qtbot, w, utterance)
    w.playback.play()
    qtbot.wait(300)
    import shiboken6

    worker = w.worker
    w.close()
    assert not worker.isRunning()
    assert w.playback.player is not None and not w.playback.player.playing
    w.deleteLater()
    qtbot.wait(100)
    QApplication.processEvents()
    assert not shiboken6.isValid(w) and not shiboken6.isValid(worker)
    leaked = [x for x in QApplication.topLevelWidgets() if id(x) not in before_widgets and x.isVisible()]
    assert leaked == []
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(
        t.ident not in before_threads and t.name.startswith("lipsync") for t in threading.enumerate()
    ):
        time.sleep(0.05)
    assert [
        t.name
        for t in threading.enumerate()
        if t.ident not in before_threads and t.name.startswith("lipsync")
    ] == []


def run_app(args: list[str], env: dict[str, str], timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lipsync_studio.ui.app", *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_screenshot_and_quit_after(model_file: Path, utterance: Path, tmp_path: Path) -> None:
    from PIL import Image

    png = tmp_path / "shot.png"
    start = time.monotonic()
    done = run_app(
        [
            str(utterance),
            "--model",
            str(model_file),
            "--compare",
            "--size",
            "1200x800",
            "--screenshot",
            str(png),
            "--quit-after",
            "15",
        ],
        dict(os.environ),
    )
    assert done.returncode == 0, done.stderr
    assert time.monotonic() - start < 60
    image = np.asarray(Image.open(png).convert("RGB"))
    assert image.shape[:2] == (800, 1200)
    head = image[60:400, :800]
    assert head.std() > 20, "the head view looks empty"


def test_without_a_display_it_says_how_to_get_one(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    done = run_app(["--quit-after", "1"], env, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "DISPLAY" in lines[0] and "lipsync convert" in lines[0]


@pytest.mark.parametrize("compare", [True, False])
def test_command_line_flags_win_over_remembered_settings(
    qtbot, make_window, model_file: Path, tmp_path: Path, compare: bool
) -> None:  # type: ignore[no-untyped-def]
    """A returning user: the settings remember Compare (the opposite of the flag) and a size."""
    from PySide6.QtCore import QSettings

    from lipsync_studio.ui.app import open_window, parse_args

    first = make_window(model_file, tmp_path)
    first.state.set_compare(not compare)
    first.resize(1200, 800)
    first.close()
    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)
    assert bool(int(settings.value("parameters/compare"))) is not compare
    flag = "--compare" if compare else "--no-compare"

    def opened(argv: list[str]):  # type: ignore[no-untyped-def]
        w = open_window(parse_args(["--model", str(model_file), *argv]), settings)
        w.show()
        # The model loads on a thread; the remembered method and L are applied then.
        qtbot.waitUntil(lambda: w.state.pipeline is not None, timeout=60000)
        qtbot.wait(50)
        return w

    w = opened([flag, "--size", "1000x700"])
    try:
        assert w.state.compare is compare and w.controls.conversion.compare.isChecked() is compare
        assert (w.width(), w.height()) == (1000, 700)
    finally:
        w.close()
        w.deleteLater()
    # Without the flags, the settings decide (and the window just closed saved the flag's Compare).
    again = opened([])
    try:
        assert again.state.compare is compare
        assert (again.width(), again.height()) == (1000, 700)
    finally:
        again.close()
        again.deleteLater()
