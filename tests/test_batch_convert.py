"""Many files at once: a folder in, one output set per file, a bad file skipped and reported."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_folder_in_parallel_with_a_bad_file(grid_utts: Path, grid_names: list[str], tmp_path: Path) -> None:
    folder = tmp_path / "lines"
    folder.mkdir()
    for name in grid_names[:6]:
        (folder / f"{name}.wav").symlink_to(grid_utts / f"{name}.wav")
    (folder / "broken.wav").write_text("not audio")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "convert", str(folder), "-o", str(out),
         "--fps", "30", "--csv", "yes", "--jobs", "2"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert any("skipped" in ln and "broken.wav" in ln for ln in lines)
    assert "converted 6 of 7 files" in lines[-1]
    for name in grid_names[:6]:
        doc = json.loads((out / f"{name}.json").read_text())
        assert doc["fps"] == 30 and len(doc["weights"]) == round(doc["audio"]["seconds"] * 30)
        assert (out / f"{name}.csv").is_file()
    assert not (out / "broken.json").exists()
