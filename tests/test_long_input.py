"""An hour of audio converts in bounded memory (issue: long input)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from lipsync_studio.io.audio import load_audio
from lipsync_studio.resources import demo_audio_path

PEAK_LIMIT_MB = 500


@pytest.mark.slow
def test_sixty_minutes_convert_under_500_mb(tmp_path: Path) -> None:
    clip = load_audio(demo_audio_path()).samples
    wav = tmp_path / "hour.wav"
    n = 16000 * 3600
    with sf.SoundFile(wav, "w", 16000, 1, "PCM_16") as fh:
        written = 0
        while written < n:
            part = clip[: n - written]
            fh.write(part)
            written += len(part)
    out = tmp_path / "hour.json"
    # A child process of its own. Its peak is read from VmHWM, which starts afresh at exec;
    # getrusage's ru_maxrss would carry over the forking pytest process's size.
    code = (
        "import sys; from lipsync_studio.cli import main; rc = main(sys.argv[1:]); "
        "print(next(l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM'))); "
        "sys.exit(rc)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, "convert", str(wav), "-o", str(out), "--fps", "30", "--solver", "qp"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    peak_mb = int(proc.stdout.strip().splitlines()[-1]) / 1024
    assert peak_mb < PEAK_LIMIT_MB, f"peak {peak_mb:.0f} MB"
    with open(out) as fh:
        doc = json.load(fh)
    weights = np.asarray(doc["weights"])
    assert weights.shape == (108000, len(doc["names"]))
    assert np.all((weights >= 0) & (weights <= 1))
