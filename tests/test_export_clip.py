"""The export job the GUI and `lipsync convert` share (pipeline.export), on GRID speech."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import ConvertConfig, SolverConfig
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError
from lipsync_studio.io.audio import Audio, load_audio
from lipsync_studio.io.export import EXPORT_FORMATS, export_paths, read_csv, read_track
from lipsync_studio.pipeline import Pipeline
from lipsync_studio.pipeline.export import export_clip

# The exact solver keeps the test quick; the rate path does not depend on which solver runs.
CONFIG = ConvertConfig(method="conventional", fps=100.0, solver=SolverConfig(solver="qp"))


@pytest.fixture(scope="module")
def clip(default_pipeline: Pipeline, grid_utts: Path) -> tuple[Audio, WeightTrack]:
    audio = load_audio(sorted(grid_utts.glob("*.wav"))[4])
    return audio, default_pipeline.track(default_pipeline.convert_audio(audio, CONFIG), audio, CONFIG)


def test_another_rate_converts_again_and_equals_convert_file_at_that_rate(
    default_pipeline: Pipeline, clip: tuple[Audio, WeightTrack], tmp_path: Path
) -> None:
    audio, track = clip
    # The config says "proposed"; the track's own method is the one exported.
    written = export_clip(
        default_pipeline, track, audio, {"json": tmp_path / "c.json", "csv": None}, fps=24,
        config=replace(CONFIG, method="proposed"),
    )  # fmt: skip
    assert written == [tmp_path / "c.json"] and not (tmp_path / "c.csv").exists()
    out = read_track(written[0])
    expected = default_pipeline.convert_file(audio.path, replace(CONFIG, fps=24.0))
    assert out.fps == 24.0 and out.params["method"] == "conventional"
    assert out.n_frames == expected.n_frames == round(audio.seconds * 24)
    np.testing.assert_allclose(out.weights, expected.weights, atol=1e-6)


def test_the_track_rate_writes_the_track_itself(
    default_pipeline: Pipeline, clip: tuple[Audio, WeightTrack], tmp_path: Path
) -> None:
    _, track = clip
    paths = export_paths(tmp_path / "same", ("json", "csv"))
    assert export_clip(default_pipeline, track, None, paths, fps=100) == [paths["json"], paths["csv"]]
    np.testing.assert_allclose(read_track(paths["json"]).weights, track.weights, atol=1e-6)
    assert read_csv(paths["csv"]).n_frames == track.n_frames


def test_bad_requests_raise_before_anything_is_written(
    default_pipeline: Pipeline, clip: tuple[Audio, WeightTrack], tmp_path: Path
) -> None:
    _, track = clip
    dest = tmp_path / "t.json"
    with pytest.raises(ExportError, match="unknown export format.*obj"):
        export_clip(default_pipeline, track, None, {"json": dest, "obj": tmp_path / "t.obj"})
    with pytest.raises(ExportError, match="24 fps converts the clip again"):
        export_clip(default_pipeline, track, None, {"json": dest}, fps=24)
    assert not dest.exists()


def test_export_paths_put_each_suffix_beside_the_stem(tmp_path: Path) -> None:
    paths = export_paths(tmp_path / "take.01", EXPORT_FORMATS)
    assert [p.name for p in paths.values()] == ["take.01.json", "take.01.fbx", "take.01.glb", "take.01.csv"]
    with pytest.raises(ExportError, match="choose from json, fbx, gltf, csv"):
        export_paths(tmp_path / "take", ["glb"])
