"""File > New speaker > Adapt under Xvfb (xcb), on GRID s4's tracked clips: the bundled model
adapted in a child process, the voice file kept, the state's calibration and the Voice box
naming it; Cancel ends the child and keeps nothing; too little speech says so. The video path's
errors (no face, no dlib) through the function the CLI and the app share."""

from __future__ import annotations

import multiprocessing
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from pytestqt.qtbot import QtBot
from shared_data import require_shared

from lipsync_studio.errors import TrackingError
from lipsync_studio.io.voice_file import load_voice
from lipsync_studio.pipeline.tracking.corpus import speaker_corpus
from lipsync_studio.resources import default_model_path

WAIT_MS = 120000
"""Adapting four clips in a niced child on a busy machine."""
CLIPS = ("bbaf2a", "bbwgza", "lbaq3p", "lgar9n")
"""Four of her clips (about 12 s of speech), all kept out of the bundled model's training."""

pytestmark = pytest.mark.usefixtures("desktop")


def _corpus(folder: Path, names: tuple[str, ...]) -> Path:
    """A tracked corpus folder of s4's clips ``names`` (links to the shared ones)."""
    utts = require_shared("grid_s4", "utts")
    folder.mkdir(parents=True)
    for name in names:
        for suffix in (".wav", ".npz"):
            (folder / f"{name}{suffix}").symlink_to(utts / f"{name}{suffix}")
    return folder


@pytest.fixture(scope="module")
def s4(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _corpus(tmp_path_factory.mktemp("clips") / "s4", CLIPS)


@pytest.fixture
def window_model() -> Path:
    """The window here opens the bundled model, trained on another speaker (s1) and not these clips."""
    return default_model_path()


@pytest.fixture
def adapter(window: object, tmp_path: Path) -> object:
    """The window's File > New speaker, keeping voices in ``tmp_path/data``."""
    window.folders.data = tmp_path / "data"  # type: ignore[attr-defined]
    window.new_speaker.tracked_cache = tmp_path / "tracked"  # type: ignore[attr-defined]
    return window.new_speaker  # type: ignore[attr-defined]


def voices(tmp_path: Path) -> list[str]:
    folder = tmp_path / "data" / "voices"
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


def test_adapting_to_her_video_makes_her_voice_active(
    qtbot: QtBot, window: object, adapter: object, s4: Path, tmp_path: Path
) -> None:
    w = window
    heard: list[object] = []
    w.state.calibrationChanged.connect(heard.append)  # type: ignore[attr-defined]
    trained = w.state.trained_pipeline  # type: ignore[attr-defined]
    label = w.controls.voice.label  # type: ignore[attr-defined]
    assert label.text() == "No calibration: each voice is heard through its own vocal-tract warp"
    dialog = adapter.open_dialog()  # type: ignore[attr-defined]
    dialog.add_paths([s4])
    assert dialog.name.text() == "s4"  # named after the folder
    stages: list[str] = []
    dialog.bars["adapting"].valueChanged.connect(lambda _: stages.append("adapting"))
    with qtbot.waitSignal(adapter.voiceMade, timeout=WAIT_MS) as made:  # type: ignore[attr-defined]
        dialog.adapt_button.click()
        assert adapter.worker is not None  # type: ignore[attr-defined]
        assert not dialog.progress.isRowVisible(dialog.bars["EM"])  # Train's bars are not shown
    result = made.args[0]

    # Progress reached its end; the voice file is there, named after her, and nothing else.
    assert stages and dialog.bars["adapting"].value() == dialog.bars["adapting"].maximum() == 4
    assert dialog.bars["tracking"].value() == dialog.bars["tracking"].maximum() == 4  # tracked before
    assert result.voice_path == tmp_path / "data" / "voices" / "s4.npz"
    assert voices(tmp_path) == ["s4.npz"]
    # The state said so once, with what the file says; conversions use the file's calibration.
    assert len(heard) == 1 and heard[0] == w.state.calibration  # type: ignore[attr-defined]
    voice = w.state.calibration  # type: ignore[attr-defined]
    assert voice["kind"] == "video" and voice["speaker"] == "s4" and voice["videos"] == 4
    assert voice["path"] == str(result.voice_path) and 10.0 < voice["seconds"] < 12.1
    assert w.state.trained_pipeline is trained  # type: ignore[attr-defined]
    again = load_voice(result.voice_path, trained.model)
    active = w.state.pipeline  # type: ignore[attr-defined]
    np.testing.assert_array_equal(active.model.neutral, again.neutral)
    assert active.model.feature_config.vtln_warp == again.feature_config.vtln_warp < 0.95
    # On her face now: the neutral the head is driven about moved.
    assert np.abs(active.neutral_shape - trained.neutral_shape).max() > 1.0
    # The Voice box names it; the dialog says where it was saved.
    assert re.fullmatch(r"Calibrated from 4 videos of s4, 1[0-2] s: voice and face \(s4\.npz\)", label.text())
    assert str(result.voice_path) in dialog.status.text()
    assert w.controls.voice.clear_button.isEnabled()  # type: ignore[attr-defined]
    assert w.feedback.errors == []  # type: ignore[attr-defined]
    w.grab_window().save(str(tmp_path / "window_adapted.png"))  # type: ignore[attr-defined]
    dialog.grab().save(str(tmp_path / "dialog_adapted.png"))

    # The same name again is refused before any work: the voice is never overwritten.
    qtbot.waitUntil(lambda: adapter.worker is None, timeout=5000)  # type: ignore[attr-defined]
    dialog.adapt_button.click()
    assert "exists already" in dialog.status.text() and adapter.worker is None  # type: ignore[attr-defined]
    assert voices(tmp_path) == ["s4.npz"] and len(heard) == 1


def test_cancel_ends_the_child_and_keeps_nothing(
    qtbot: QtBot, window: object, adapter: object, s4: Path, tmp_path: Path
) -> None:
    w = window
    dialog = adapter.open_dialog()  # type: ignore[attr-defined]
    dialog.add_paths([s4])
    dialog.name.setText("gone")
    dialog.adapt_button.click()
    qtbot.waitUntil(lambda: dialog.status.text().startswith(("reading corpus", "adapting")), timeout=WAIT_MS)
    (child,) = [p for p in multiprocessing.active_children() if p.name == "lipsync-adapt"]
    pid = child.pid
    assert pid is not None
    dialog.cancel_button.click()
    qtbot.waitUntil(lambda: adapter.worker is None, timeout=WAIT_MS)  # type: ignore[attr-defined]
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # gone, and reaped
    assert "cancelled" in dialog.status.text(), dialog.status.text()
    assert dialog.adapt_button.isEnabled()
    assert voices(tmp_path) == []
    assert not w.state.calibrated  # type: ignore[attr-defined]


def test_too_little_speech_says_so_and_changes_nothing(
    qtbot: QtBot, window: object, adapter: object, tmp_path: Path
) -> None:
    w = window
    dialog = adapter.open_dialog()  # type: ignore[attr-defined]
    dialog.add_paths([_corpus(tmp_path / "one clip", CLIPS[:1])])  # one clip: about 3 s of speech
    assert dialog.name.text() == "one clip"
    dialog.adapt_button.click()
    qtbot.waitUntil(lambda: adapter.worker is None, timeout=WAIT_MS)  # type: ignore[attr-defined]
    message = w.feedback.errors[-1]  # type: ignore[attr-defined]
    assert "too little to calibrate" in message and "give at least 5 s" in message
    assert message in dialog.status.text()
    assert voices(tmp_path) == [] and not w.state.calibrated  # type: ignore[attr-defined]


# -- the video path, without the app ---------------------------------------------------------
def test_a_video_without_a_face_is_named_with_what_to_do(tmp_path: Path) -> None:
    import subprocess

    from lipsync_studio.io.video import ffmpeg_exe

    video = tmp_path / "wall.mp4"
    subprocess.run(
        [ffmpeg_exe(), "-y", "-loglevel", "error",
         "-f", "lavfi", "-i", "testsrc=size=320x240:rate=25:duration=1",
         "-f", "lavfi", "-i", "sine=frequency=220:duration=1", "-c:v", "libx264", "-preset", "ultrafast",
         "-pix_fmt", "yuv420p", "-c:a", "aac", str(video)],
        check=True,
    )  # fmt: skip
    with pytest.raises(TrackingError) as caught:
        speaker_corpus([video], cache=tmp_path / "tracked")
    message = str(caught.value)
    assert "none of the videos could be tracked" in message and str(video) in message
    assert "no face found" in message and "facing the camera" in message


def test_without_dlib_the_video_path_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    video = sorted(require_shared("grid_s4", "video").glob("*.mpg"))[0]
    monkeypatch.setitem(sys.modules, "dlib", None)  # import dlib raises ImportError
    with pytest.raises(TrackingError, match=re.escape("pip install lipsync-studio[tracking]")):
        speaker_corpus([video], cache=tmp_path / "tracked")
    assert not (tmp_path / "tracked").exists()
    # A tracked corpus folder needs no tracking, so no dlib.
    assert speaker_corpus([_corpus(tmp_path / "s4", CLIPS[:2])]) == tmp_path / "s4"
