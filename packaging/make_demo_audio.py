"""Make the bundled demo audio (assets/audio/demo.wav) with espeak-ng.

The demo is the project's own synthetic speech, never a corpus file. Run:
    python packaging/make_demo_audio.py
Needs the Debian package espeak-ng.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import soundfile as sf
import soxr

TEXT = (
    "Hello, and welcome to Lipsync Studio. "
    "Watch the lips open wide, then close for the quiet parts. "
    "Bob and Mary fly over the blue hills."
)
RATE = 16000


def main() -> int:
    if shutil.which("espeak-ng") is None:
        print("espeak-ng is not installed: apt-get install espeak-ng", file=sys.stderr)
        return 2
    out = Path(__file__).resolve().parent.parent / "assets" / "audio" / "demo.wav"
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "speech.wav"
        subprocess.run(["espeak-ng", "-v", "en-gb", "-s", "150", "-g", "6", "-w", str(raw), TEXT], check=True)
        y, rate = sf.read(raw, dtype="float32")
    y = soxr.resample(y, rate, RATE)
    pad = np.zeros(int(0.4 * RATE), dtype=np.float32)
    y = np.concatenate([pad, 0.8 * y / max(np.abs(y).max(), 1e-6), pad])
    sf.write(out, y, RATE, subtype="PCM_16")
    print(f"wrote {out} ({len(y) / RATE:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
