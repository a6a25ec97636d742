"""A read-only, full or missing output folder: `lipsync convert` and `lipsync export` are one
line and exit 2, leave no partial file of the set, and keep the previous exports."""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import soundfile as sf
from bad_input_helpers import Run, listing

from lipsync_studio.cli import main

pytestmark = pytest.mark.usefixtures("bundled_model_read_once")


def _read_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """A read-only folder: creating any file in it fails with EROFS (tests run as root, so a
    chmod would not stop the writes)."""
    import lipsync_studio.io.atomic as atomic

    def refuse(*args: object, **kwargs: object) -> tuple[int, str]:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(atomic.tempfile, "mkstemp", refuse)


def _disk_full_on(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    """The disk fills up halfway through writing the file called ``name``, after some of its
    bytes are really on disk."""
    import lipsync_studio.io.atomic as atomic

    real_write, real_mkstemp = atomic._write_all, atomic.tempfile.mkstemp
    opened: list[str] = []

    def mkstemp(*args: object, **kwargs: object) -> tuple[int, str]:
        fd, tmp = real_mkstemp(*args, **kwargs)  # type: ignore[call-overload]
        opened.append(Path(tmp).name)
        return int(fd), str(tmp)

    def write(fh: Any, data: bytes) -> None:
        if opened and opened[-1].startswith(f".{name}."):
            real_write(fh, bytes(data)[: len(data) // 2])
            fh.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_write(fh, data)

    monkeypatch.setattr(atomic.tempfile, "mkstemp", mkstemp)
    monkeypatch.setattr(atomic, "_write_all", write)


def _convert_all(out_dir: Path, audio: Path) -> list[object]:
    return [
        "convert", audio, "-o", out_dir / "w.json", "--fbx", out_dir / "w.fbx",
        "--gltf", out_dir / "w.glb", "--csv", out_dir / "w.csv",
    ]  # fmt: skip


@pytest.fixture
def track_json(short_wav: Path, tmp_path: Path) -> Path:
    path = tmp_path / "track" / "w.json"
    path.parent.mkdir()
    assert main(["convert", str(short_wav), "-o", str(path)]) == 0
    return path


@pytest.mark.parametrize("command", ["convert", "export"])
def test_read_only_output_folder(
    command: str,
    short_wav: Path,
    tmp_path: Path,
    cli: Callable[..., Run],
    monkeypatch: pytest.MonkeyPatch,
    request: pytest.FixtureRequest,
) -> None:
    track_json = request.getfixturevalue("track_json") if command == "export" else None
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    _read_only(monkeypatch)
    if command == "convert":
        run = cli(*_convert_all(out_dir, short_wav))
    else:
        run = cli(
            "export",
            track_json,
            "--json",
            out_dir / "w.json",
            "--fbx",
            out_dir / "w.fbx",
            "--csv",
            out_dir / "w.csv",
        )
    line = run.error_line(command)
    assert "not writable" in line and str(out_dir) in line
    assert listing(out_dir) == set()


@pytest.mark.parametrize(
    ("command", "failing"),
    [("convert", "json"), ("convert", "csv"), ("export", "fbx"), ("export", "glb")],
)
def test_full_disk_leaves_no_partial_file(
    command: str,
    failing: str,
    short_wav: Path,
    tmp_path: Path,
    cli: Callable[..., Run],
    monkeypatch: pytest.MonkeyPatch,
    request: pytest.FixtureRequest,
) -> None:
    """Whichever export hits the full disk, none of the set is left behind: a set of exports
    with one missing would pass for a complete run."""
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    track_json = request.getfixturevalue("track_json") if command == "export" else None
    _disk_full_on(monkeypatch, f"w.{failing}")
    if command == "convert":
        run = cli(*_convert_all(out_dir, short_wav))
    else:
        run = cli(
            "export", track_json, "--json", out_dir / "w.json", "--fbx", out_dir / "w.fbx",
            "--gltf", out_dir / "w.glb", "--csv", out_dir / "w.csv",
        )  # fmt: skip
    line = run.error_line(command)
    assert "disk is full" in line and f"w.{failing}" in line
    assert listing(out_dir) == set()


def test_full_disk_keeps_the_previous_exports(
    short_wav: Path, tmp_path: Path, cli: Callable[..., Run], monkeypatch: pytest.MonkeyPatch
) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert cli(*_convert_all(out_dir, short_wav)).code == 0
    before = {p.name: p.read_bytes() for p in out_dir.iterdir()}
    assert set(before) == {"w.json", "w.fbx", "w.glb", "w.csv"}
    _disk_full_on(monkeypatch, "w.csv")
    sf.write(tmp_path / "other.wav", np.zeros(16000), 16000)
    cli(*_convert_all(out_dir, tmp_path / "other.wav")).error_line("convert")
    after = {p.name: p.read_bytes() for p in out_dir.iterdir()}
    assert after == before, "a failed run changed the earlier exports"


def test_output_folder_missing_or_output_is_a_folder(
    short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    line = cli("convert", short_wav, "-o", tmp_path / "nope" / "w.json").error_line("convert")
    assert "does not exist" in line
    (tmp_path / "w.json").mkdir()
    line = cli("convert", short_wav, "-o", tmp_path / "w.json").error_line("convert")
    assert "is a folder" in line
