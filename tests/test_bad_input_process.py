"""The real command line, as a process: bad audio, a model with a pickle payload and a bad
parameter are each one line on stderr and exit 2, and the payload never runs."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from bad_input_helpers import MARKER, Payload, bundled_arrays

pytestmark = pytest.mark.usefixtures("bundled_model_read_once")


def _process(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, PYTHONWARNINGS="ignore"),
    )


@pytest.fixture
def bad_files(tmp_path: Path) -> Iterator[dict[str, Path]]:
    (tmp_path / "random.wav").write_bytes(np.random.default_rng(8).bytes(4096))
    model = tmp_path / "evil.npz"
    MARKER[:] = [str(tmp_path / "payload-ran")]
    arrays = bundled_arrays()
    arrays["payload"] = np.array([Payload()], dtype=object)
    np.savez(model, **arrays)
    yield {"audio": tmp_path / "random.wav", "model": model}


def test_as_a_process_bad_input_is_one_line_and_exit_2(
    bad_files: dict[str, Path], short_wav: Path, tmp_path: Path
) -> None:
    for args in (
        ("convert", bad_files["audio"], "-o", tmp_path / "w.json"),
        ("convert", short_wav, "-o", tmp_path / "w.json", "--model", bad_files["model"]),
        ("convert", short_wav, "-o", tmp_path / "w.json", "--beta", "nan"),
    ):
        proc = _process(*args)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert proc.stderr.startswith("lipsync convert: error: ")
    assert not (tmp_path / "w.json").exists()
    assert not (tmp_path / "payload-ran").exists()
