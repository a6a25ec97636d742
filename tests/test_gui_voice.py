"""Voice calibration and articulation in the desktop app, on real GRID audio under Xvfb."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from desktop_env import open_and_wait

pytestmark = pytest.mark.usefixtures("desktop", "clip")

CONVERT_TIMEOUT_MS = 60000
UNCALIBRATED = "No calibration: each voice is heard through its own vocal-tract warp"


@pytest.fixture(scope="module")
def utterance(grid_utts: Path, grid_names: list[str]) -> Path:
    """A clip the small model did not train on (it trains on the first 120 names)."""
    return grid_utts / f"{grid_names[200]}.wav"


@pytest.fixture(scope="module")
def voice_files(grid_utts: Path, grid_names: list[str]) -> list[Path]:
    """About 24 s of unlabelled speech the model did not train on, in eight files."""
    return [grid_utts / f"{n}.wav" for n in grid_names[300:308]]


@pytest.fixture(scope="module")
def other_voice(grid_utts: Path, grid_names: list[str], voice_files: list[Path], tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    """A voice file calibrated for another model (trained on other utterances)."""
    from lipsync_studio.config import TrainConfig
    from lipsync_studio.core.training import train_model
    from lipsync_studio.data.corpus import read_corpus
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.io.voice_file import save_voice
    from lipsync_studio.pipeline.pipeline import Pipeline

    corpus = read_corpus(grid_utts, names=grid_names[400:412])
    config = TrainConfig(
        mixtures=2,
        aux_mixtures=2,
        history=3,
        histories=(3,),
        max_iter=5,
        methods=("conventional", "proposed"),
    )
    other = Pipeline(train_model(corpus.utterances, corpus.kind, train_config=config), None)
    adapted = other.calibrate([load_audio(p) for p in voice_files])
    return save_voice(tmp_path_factory.mktemp("voice") / "other.npz", adapted, base=other.model)


@pytest.fixture
def clip(window, qtbot, utterance: Path) -> Path:  # type: ignore[no-untyped-def]
    """The utterance converted in the window (on the small real-data model, which has
    articulation scales): every test here starts from it."""
    open_and_wait(qtbot, window, utterance, timeout_ms=CONVERT_TIMEOUT_MS)
    return utterance


def converted(window) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """Copies of the current clip's PCA trajectories and weights, by method."""
    r = window.state.results
    return {f"pca/{m}": p.copy() for m, p in r.pca.items()} | {
        f"weights/{m}": w.copy() for m, w in r.weights.items()
    }


def assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def calibrate(qtbot, window, voice_files: list[Path]) -> None:  # type: ignore[no-untyped-def]
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=CONVERT_TIMEOUT_MS):
        assert window.voice.calibrate_from_files(voice_files)
        assert window.voice.job is not None  # on its thread, not the GUI's


def test_calibrating_from_files_converts_again_and_clearing_restores_the_numbers(
    qtbot, window, voice_files: list[Path], model_file: Path
) -> None:  # type: ignore[no-untyped-def]
    label = window.controls.voice.label
    assert label.text() == UNCALIBRATED
    trained = window.state.pipeline
    before = converted(window)

    calibrate(qtbot, window, voice_files)
    assert window.state.calibrated and window.state.pipeline is not trained
    seconds = window.state.pipeline.voice["seconds"]
    assert 20.0 < seconds < 30.0  # eight GRID utterances of about 3 s
    warp = window.state.pipeline.model.feature_config.vtln_warp
    assert label.text() == (
        f"Calibrated from {seconds:.0f} s of speech, warp {warp:.2f} ({voice_files[0].name} + 7 more)"
    )
    after = converted(window)
    for method in ("conventional", "proposed"):
        # The same clip through the voice's GMMs: another trajectory, of the same length.
        assert after[f"pca/{method}"].shape == before[f"pca/{method}"].shape
        assert not np.allclose(after[f"pca/{method}"], before[f"pca/{method}"], atol=1e-6), method
    # The shape model and head are the trained pipeline's: only where the GMMs listen moved.
    assert window.state.pipeline.model.visual_model is trained.model.visual_model

    with qtbot.waitSignal(window.display.resultsDrawn, timeout=CONVERT_TIMEOUT_MS):
        window.voice.clear()
    assert window.state.pipeline is trained and not window.state.calibrated
    assert label.text() == UNCALIBRATED
    assert_same(converted(window), before)

    # Another model loaded while calibrated: the label goes back to "as trained".
    calibrate(qtbot, window, voice_files)
    with qtbot.waitSignal(window.state.pipelineChanged, timeout=CONVERT_TIMEOUT_MS):
        window.loading.load_pipeline(str(model_file))
    assert label.text() == UNCALIBRATED
    assert not window.state.calibrated and window.state.pipeline.voice == {}


def test_a_saved_voice_loads_to_the_same_numbers(
    qtbot, window, voice_files: list[Path], tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    calibrate(qtbot, window, voice_files)
    calibrated = converted(window)
    text = window.controls.voice.label.text()
    with qtbot.waitSignal(window.voice.saved, timeout=CONVERT_TIMEOUT_MS) as blocker:
        assert window.voice.save(tmp_path / "voice.npz")
    assert blocker.args == [tmp_path / "voice.npz"] and (tmp_path / "voice.npz").is_file()
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=CONVERT_TIMEOUT_MS):
        window.voice.clear()
    assert window.controls.voice.label.text() == UNCALIBRATED

    with qtbot.waitSignal(window.display.resultsDrawn, timeout=CONVERT_TIMEOUT_MS):
        assert window.voice.load(tmp_path / "voice.npz")
    assert window.state.calibrated
    assert_same(converted(window), calibrated)
    # The same speech, now named by the voice file it came from.
    assert text.split(" (")[0] in window.controls.voice.label.text()
    assert window.controls.voice.label.text().endswith("(voice.npz)")


def test_saving_without_a_calibration_says_so(qtbot, window, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    with qtbot.waitSignal(window.voice.failed, timeout=5000) as blocker:
        assert not window.voice.save(tmp_path / "voice.npz")
    assert "calibrate to a voice first" in blocker.args[0]
    assert not (tmp_path / "voice.npz").exists()


def test_a_voice_for_another_model_is_refused_and_changes_nothing(qtbot, window, other_voice: Path) -> None:  # type: ignore[no-untyped-def]
    pipeline, generation, before = window.state.pipeline, window.conversion.generation, converted(window)
    with qtbot.waitSignal(window.voice.failed, timeout=CONVERT_TIMEOUT_MS) as blocker:
        assert window.voice.load(other_voice)
    message = blocker.args[0]
    assert "another model" in message and "\n" not in message
    assert window.feedback.errors[-1] == message == window.statusBar().currentMessage()
    qtbot.waitUntil(lambda: window.voice.job is None, timeout=5000)
    assert window.state.pipeline is pipeline and window.conversion.generation == generation
    assert window.controls.voice.label.text() == UNCALIBRATED
    assert_same(converted(window), before)


def test_under_five_seconds_of_speech_says_so_and_changes_nothing(
    qtbot, window, voice_files: list[Path]
) -> None:  # type: ignore[no-untyped-def]
    pipeline, generation = window.state.pipeline, window.conversion.generation
    with qtbot.waitSignal(window.voice.failed, timeout=CONVERT_TIMEOUT_MS) as blocker:
        assert window.voice.calibrate_from_files(voice_files[:1])  # one GRID utterance, about 3 s
    assert "too little to calibrate" in blocker.args[0] and "at least 5 s" in blocker.args[0]
    qtbot.waitUntil(lambda: window.voice.job is None, timeout=5000)
    assert window.state.pipeline is pipeline and window.conversion.generation == generation
    assert window.controls.voice.label.text() == UNCALIBRATED
    assert not window.controls.voice.progress_row.isVisibleTo(window.controls)


def test_calibrating_from_the_microphone_counts_down_and_calibrates(qtbot, window, utterance: Path) -> None:  # type: ignore[no-untyped-def]
    # The null sink's monitor hears the clip played on a loop: about 6 s of GRID speech.
    window.state.set_input_device("pulse")
    window.state.set_output_device("pulse")
    window.state.set_loop(True)
    assert window.playback.play()
    with qtbot.waitSignal(window.state.calibrationChanged, timeout=CONVERT_TIMEOUT_MS):
        assert window.voice.calibrate_from_microphone(6.0)
        assert window.voice.recorder is not None
        qtbot.waitUntil(lambda: window.voice.recorder.frames_written > 16000, timeout=10000)
        bar = window.controls.voice.bar
        assert window.controls.voice.progress_row.isVisibleTo(window.controls) and bar.maximum() == 60
        qtbot.waitUntil(lambda: bar.value() >= 10 and "s left" in bar.format(), timeout=5000)
        # The microphone is the calibration's until it is done.
        assert not window.recording.start()
    window.playback.stop()
    seconds = window.state.pipeline.voice["seconds"]
    assert 5.9 <= seconds <= 6.5
    assert window.controls.voice.label.text().startswith(f"Calibrated from {seconds:.0f} s of speech, warp ")
    assert window.voice.recorder is None


def test_articulation_opens_the_mouth_wider(qtbot, window) -> None:  # type: ignore[no-untyped-def]
    assert window.state.convert_config.articulation == 0.0
    jaw = window.state.pipeline.names.index("jawOpen")
    at_zero = converted(window)
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=CONVERT_TIMEOUT_MS):
        window.controls.conversion.articulation.box.setValue(1.0)  # the slider's spin box, as a user types
    assert window.state.convert_config.articulation == 1.0
    at_one = converted(window)
    for method in ("conventional", "proposed"):
        zero, one = at_zero[f"weights/{method}"][:, jaw], at_one[f"weights/{method}"][:, jaw]
        assert np.ptp(one) > 1.05 * np.ptp(zero), method
        # Variance scaling about the training mean: the PCA trajectories spread out.
        assert at_one[f"pca/{method}"].std(axis=0).sum() > at_zero[f"pca/{method}"].std(axis=0).sum()
    assert window.exporter.current_track().params["articulation"] == 1.0
