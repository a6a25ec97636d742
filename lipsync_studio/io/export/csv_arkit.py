"""Live Link Face / ARKit CSV: ``Timecode,BlendShapeCount,`` then the 52 ARKit weights per frame.

The columns follow Live Link Face's CSV export (its PascalCase names, its order, see
``name_map.ARKIT_52``). The app appends nine head and eye rotation columns; this writer has no
head pose and stops at the 52 blendshapes, and the reader ignores any extra columns.

Timecode ``HH:MM:SS:FF.mmm``: FF is the frame within the second at the track's frame rate, and
``.mmm`` the sub-frame part in thousandths of a frame (always ``.000`` here, since rows fall on
frames). The first row is 00:00:00:00.000. Reading converts each timecode to seconds with the
frame rate and, if the rows are not evenly spaced (a capture that dropped frames), interpolates
them onto an even grid.
"""

from __future__ import annotations

import io
import logging
import math
import re
from pathlib import Path

import numpy as np

from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError
from lipsync_studio.io.atomic import atomic_write_text
from lipsync_studio.io.export.name_map import ARKIT_52, arkit_name, to_arkit

logger = logging.getLogger(__name__)

CSV_COLUMNS: tuple[str, ...] = tuple(n[0].upper() + n[1:] for n in ARKIT_52)
"""The 52 blendshape columns as Live Link Face spells them (``EyeBlinkLeft`` ...)."""

_TIMECODE = re.compile(r"^\s*(\d+):(\d{1,2}):(\d{1,2}):(\d+)(?:\.(\d+))?\s*$")


def timecodes(n_frames: int, fps: float) -> list[str]:
    """``HH:MM:SS:FF.000`` for frames 0 .. n_frames-1 at an integer frame rate ``fps``."""
    rate = int(round(fps))
    if not math.isclose(rate, fps):
        raise ExportError(f"CSV timecodes need a whole frame rate, got {fps}; resample with --fps")
    k = np.arange(n_frames, dtype=np.int64)
    ff = k % rate
    secs = k // rate
    return [
        f"{h:02d}:{m:02d}:{s:02d}:{f:02d}.000"
        for h, m, s, f in zip(
            (secs // 3600).tolist(),
            (secs // 60 % 60).tolist(),
            (secs % 60).tolist(),
            ff.tolist(),
            strict=True,
        )
    ]


def dumps_csv(track: WeightTrack) -> str:
    """The track as Live Link Face CSV text (ARKit 52 columns, absent channels 0)."""
    arkit = np.clip(to_arkit(track), 0.0, 1.0)
    tcs = timecodes(track.n_frames, track.fps)
    buf = io.StringIO()
    buf.write("Timecode,BlendShapeCount," + ",".join(CSV_COLUMNS) + "\n")
    count = str(len(CSV_COLUMNS))
    body = np.char.mod("%.6f", arkit)
    for tc, row in zip(tcs, body.tolist(), strict=True):
        buf.write(tc + "," + count + "," + ",".join(row) + "\n")
    return buf.getvalue()


def write_csv(track: WeightTrack, path: str | Path) -> Path:
    """Write ``track`` as a Live Link Face CSV, atomically."""
    return atomic_write_text(path, dumps_csv(track))


def _parse_timecode(text: str, fps: float, where: str) -> float:
    m = _TIMECODE.match(text)
    if m is None:
        raise ExportError(f"{where}: timecode {text!r} is not HH:MM:SS:FF[.mmm]")
    h, mi, s, ff = (int(m.group(i)) for i in range(1, 5))
    sub = int(m.group(5)) / 10 ** len(m.group(5)) if m.group(5) else 0.0
    return h * 3600 + mi * 60 + s + (ff + sub) / fps


def _infer_fps(codes: list[str], where: str) -> float:
    frames = []
    for c in codes:
        m = _TIMECODE.match(c)
        if m is None:
            raise ExportError(f"{where}: timecode {c!r} is not HH:MM:SS:FF[.mmm]")
        frames.append((int(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))))
    seconds = [f[:3] for f in frames]
    if len(set(seconds)) < 2:
        raise ExportError(
            f"{where}: the take is shorter than a second, so its frame rate cannot be read from "
            "the timecodes; pass fps explicitly"
        )
    return float(max(f[3] for f in frames) + 1)


def read_csv(path: str | Path, *, fps: float | None = None) -> WeightTrack:
    """Read a Live Link Face CSV into a WeightTrack on the 52 ARKit names.

    Parameters
    ----------
    path : the CSV file
    fps : frame rate of the timecodes; None reads it as the largest FF + 1 (needs a take of
        at least a second)

    Returns
    -------
    WeightTrack with names ``ARKIT_52`` (camelCase) and weights (T, 52); ARKit columns the
    file lacks are 0.
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8-sig").splitlines()
    except FileNotFoundError as e:
        raise ExportError(f"CSV {p} does not exist; check the path") from e
    except (OSError, UnicodeDecodeError) as e:
        raise ExportError(f"cannot read CSV {p}: {e}") from e
    lines = [ln for ln in lines if ln.strip()]
    if not lines:
        raise ExportError(f"CSV {p} is empty")
    header = [h.strip() for h in lines[0].split(",")]
    if len(header) < 3 or header[0].lower() != "timecode" or header[1].lower() != "blendshapecount":
        raise ExportError(
            f"CSV {p}: the header must start with Timecode,BlendShapeCount "
            "(Live Link Face layout), "
            f"got {','.join(header[:3])}"
        )
    columns = {}
    for i, h in enumerate(header[2:], start=2):
        a = arkit_name(h)
        if a is not None and a not in columns:
            columns[a] = i
    if not columns:
        raise ExportError(f"CSV {p}: no ARKit blendshape columns in the header")
    rows = [ln.split(",") for ln in lines[1:]]
    for r, row in enumerate(rows, start=2):
        if len(row) < len(header):
            raise ExportError(
                f"CSV {p}: line {r} has {len(row)} fields, the header has {len(header)}"
            )
    codes = [row[0] for row in rows]
    rate = float(fps) if fps is not None else _infer_fps(codes, str(p))
    t = np.array([_parse_timecode(c, rate, str(p)) for c in codes], dtype=np.float64)
    try:
        values = np.array(
            [[float(row[i]) for i in columns.values()] for row in rows], dtype=np.float64
        )
    except ValueError as e:
        raise ExportError(f"CSV {p}: a blendshape value is not a number ({e})") from e
    weights = np.zeros((len(rows), len(ARKIT_52)), dtype=np.float64)
    for k, a in enumerate(columns):
        weights[:, ARKIT_52.index(a)] = values[:, k]
    if len(rows) > 1:
        t = t - t[0]
        step = np.diff(t)
        if np.any(step <= 0):
            raise ExportError(f"CSV {p}: timecodes must increase from row to row")
        if not np.allclose(step, 1.0 / rate, atol=0.25 / rate):
            logger.info("%s: uneven timecodes; interpolating onto a %g fps grid", p, rate)
            grid = np.arange(int(round(t[-1] * rate)) + 1) / rate
            weights = np.stack(
                [np.interp(grid, t, weights[:, j]) for j in range(weights.shape[1])], 1
            )
    if not np.all(np.isfinite(weights)):
        raise ExportError(f"CSV {p}: blendshape values must be finite")
    return WeightTrack(
        fps=rate, names=ARKIT_52, weights=np.clip(weights, 0.0, 1.0), head={"name": "arkit52"}
    )
