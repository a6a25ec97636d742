"""File > New speaker from videos…, under Xvfb (xcb): six GRID videos and a bad file tracked and
trained in a child process with small M, the held-out table shown, the model loaded and offered
by Model…; a cancelled flow leaves nothing; and the flow without Qt (``pipeline.new_speaker``)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pytestqt.qtbot import QtBot
from shared_data import require_shared

from lipsync_studio.config import TrainConfig
from lipsync_studio.core.evaluation import TRAINING_MEAN, evaluate_model
from lipsync_studio.core.training import make_segments
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.errors import CorpusError, ParameterError
from lipsync_studio.io.model_file import load_model
from lipsync_studio.pipeline.new_speaker import (
    SpeakerCancelled,
    build_speaker,
    split_held_out,
)
from lipsync_studio.resources import default_model_path

WAIT_MS = 240000
"""Tracking six videos and training run in a niced child on a busy machine."""
SMALL = TrainConfig(mixtures=4, aux_mixtures=4, history=3, histories=(3,), max_iter=10)
"""Small M and few EM iterations: the flow is what is tested, not the model's quality."""

pytestmark = pytest.mark.usefixtures("desktop")


@pytest.fixture(scope="module")
def videos() -> list[Path]:
    found = sorted(require_shared("grid_s1", "video").glob("*.mpg"))[:6]
    assert len(found) == 6
    return found


@pytest.fixture
def window_model() -> Path:
    """The window here opens the bundled model."""
    return default_model_path()


@pytest.fixture
def speaker(window: object, tmp_path: Path) -> object:
    """The window's File > New speaker, training with small M into ``tmp_path/data``."""
    window.new_speaker.train_config = SMALL  # type: ignore[attr-defined]
    window.folders.data = tmp_path / "data"  # type: ignore[attr-defined]
    return window.new_speaker  # type: ignore[attr-defined]


def leftovers(data: Path) -> list[str]:
    """Anything in the data folder but finished speakers and models."""
    return sorted(
        str(p.relative_to(data)) for p in data.rglob("*") if ".partial" in str(p) or ".tmp" in p.name
    )


def trigger_menu(window: object, text: str) -> None:
    for menu_action in window.menuBar().actions():  # type: ignore[attr-defined]
        menu = menu_action.menu()
        for action in menu.actions() if menu is not None else []:
            if action.text() == text:
                action.trigger()
                return
    raise AssertionError(f"no menu item {text!r}")


@pytest.mark.slow
@pytest.mark.usefixtures("speaker")
def test_new_speaker_from_videos_shows_the_table_and_loads_the_model(
    qtbot: QtBot, window: object, videos: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from lipsync_studio.ui import loading

    w = window
    bad = tmp_path / "phone take.mp4"
    bad.write_text("this is not a video\n")
    trigger_menu(w, "&New speaker from videos…")
    dialog = w.new_speaker.dialog  # type: ignore[attr-defined]
    assert dialog is not None and dialog.isVisible()
    dialog.add_paths([*videos, bad])
    dialog.name.setText("Alex")
    stages: list[str] = []
    dialog.bars["tracking"].valueChanged.connect(lambda _: stages.append("tracking"))
    dialog.bars["EM"].valueChanged.connect(lambda _: stages.append("EM"))
    dialog.grab().save(str(tmp_path / "dialog_before.png"))
    with qtbot.waitSignal(w.new_speaker.speakerMade, timeout=WAIT_MS) as made:  # type: ignore[attr-defined]
        dialog.start_button.click()
        qtbot.waitUntil(lambda: dialog.cancel_button.isVisible(), timeout=5000)
    result = made.args[0]
    qtbot.waitUntil(lambda: w.state.pipeline.model_path == str(result.model_path), timeout=WAIT_MS)  # type: ignore[attr-defined]
    dialog.grab().save(str(tmp_path / "dialog_done.png"))

    # Each stage showed progress, tracking first; the bad file is named with its reason.
    assert "tracking" in stages and "EM" in stages and stages.index("tracking") < stages.index("EM")
    assert dialog.bars["tracking"].value() == dialog.bars["tracking"].maximum() == 7
    assert len(result.skipped) == 1 and str(bad) in result.skipped[0] and "not a video" in result.skipped[0]
    assert str(bad) in dialog.status.text()
    # The table: each method and the baseline, with numbers that evaluating the saved model on
    # its held-out utterance gives again.
    assert dialog.table.isVisible()
    rows = {
        dialog.table.item(i, 0).text(): float(dialog.table.item(i, 1).text())
        for i in range(dialog.table.rowCount())
    }
    assert set(rows) == {"conventional", "proposed", "trajectory", TRAINING_MEAN}
    assert all(math.isfinite(v) and v > 0 for v in rows.values())
    assert len(result.held_out) == 1 and len(result.trained_on) == 5
    model = load_model(result.model_path)
    assert model.meta["held_out"] == result.held_out
    held = read_corpus(result.corpus_dir, names=result.held_out)
    again = evaluate_model(
        model, make_segments(held.utterances, model.visual_model, model.feature_config), model.methods
    )
    for method, value in rows.items():
        assert value == pytest.approx(again[method]["rmse"], abs=1e-3), method
    # Loaded in the window, kept in the data folder with its corpus, nothing half-made beside it.
    assert w.feedback.errors == []  # type: ignore[attr-defined]
    assert w.controls.model.model_label.text().startswith("Alex.npz")  # type: ignore[attr-defined]
    assert result.model_path == tmp_path / "data" / "models" / "Alex.npz"
    assert sorted(p.stem for p in result.corpus_dir.glob("*.npz")) == sorted(v.stem for v in videos)
    assert leftovers(tmp_path / "data") == []
    # Model… opens on the folder that lists it.
    asked: list[str] = []

    def get_open_file_name(parent: object, caption: str, folder: str, *args: object) -> tuple[str, str]:
        asked.append(folder)
        return "", ""

    monkeypatch.setattr(loading.QFileDialog, "getOpenFileName", get_open_file_name)
    w.controls.model.model_button.click()  # type: ignore[attr-defined]
    assert asked and result.model_path in Path(asked[0]).glob("*.npz")
    # The same name again is refused, saying why.
    dialog.start_button.click()
    assert "exists already" in dialog.status.text()


@pytest.mark.usefixtures("speaker")
def test_cancelling_the_flow_leaves_nothing(
    qtbot: QtBot, window: object, videos: list[Path], tmp_path: Path
) -> None:
    w = window
    dialog = w.new_speaker.open_dialog()  # type: ignore[attr-defined]
    dialog.add_paths(videos[:3])
    dialog.name.setText("Gone")
    dialog.start_button.click()
    qtbot.waitUntil(lambda: dialog.bars["tracking"].value() >= 1, timeout=WAIT_MS)
    with qtbot.waitSignal(w.new_speaker.worker.finished, timeout=WAIT_MS):  # type: ignore[attr-defined]
        dialog.cancel_button.click()
    assert "cancelled" in dialog.status.text()
    assert not dialog.table.isVisible() and dialog.start_button.isEnabled()
    data = tmp_path / "data"
    assert not (data / "models").exists() or list((data / "models").iterdir()) == []
    assert not (data / "speakers").exists() or list((data / "speakers").iterdir()) == []


@pytest.mark.usefixtures("speaker")
def test_an_empty_or_bad_name_is_refused_before_any_work(
    qtbot: QtBot, window: object, videos: list[Path]
) -> None:
    dialog = window.new_speaker.open_dialog()  # type: ignore[attr-defined]
    dialog.start_button.click()
    assert "add some videos" in dialog.status.text()
    dialog.add_paths(videos[:2])
    for name, says in (("", "give the new speaker a name"), ("../x", "cannot name a speaker")):
        dialog.name.setText(name)
        dialog.start_button.click()
        assert says in dialog.status.text()
        assert window.new_speaker.worker is None  # type: ignore[attr-defined]


def test_the_flow_without_qt_cancels_in_training_and_leaves_nothing(
    videos: list[Path], tmp_path: Path
) -> None:
    seen: list[tuple[str, int, int]] = []
    with pytest.raises(SpeakerCancelled):
        build_speaker(
            videos[:2],
            "Sam",
            train_config=SMALL,
            data_dir=tmp_path,
            progress=lambda *a: seen.append(a),
            should_stop=lambda: any(stage == "EM" for stage, _, _ in seen),
        )
    assert [s for s in seen if s[0] == "tracking"] == [
        ("tracking", 0, 2),
        ("tracking", 1, 2),
        ("tracking", 2, 2),
    ]
    assert ("EM", 0, 4) in seen
    assert list(tmp_path.rglob("*")) == [tmp_path / "speakers"]


@pytest.mark.parametrize(("count", "held"), [(2, 1), (6, 1), (18, 2), (40, 4)])
def test_held_out_share(count: int, held: int) -> None:
    names = [f"u{i:02d}" for i in range(count)]
    out = split_held_out(names, hold_out=0.1, random_state=0)
    assert len(out) == held and set(out) <= set(names)
    assert out == split_held_out(list(reversed(names)), hold_out=0.1, random_state=0)
    with pytest.raises(ParameterError):
        split_held_out(names, hold_out=1.0, random_state=0)
    with pytest.raises(CorpusError, match="at least two"):
        split_held_out(names[:1], hold_out=0.1, random_state=0)
