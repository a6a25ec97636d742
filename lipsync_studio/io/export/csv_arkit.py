"""Live Link Face / ARKit CSV: ``Timecode,BlendShapeCount,`` then the 52 ARKit weights per frame.

The one reader and writer of the format: the app's CSV export, its read-back, and the takes
``lipsync import-take`` turns into a corpus all go through this module.

The columns follow Live Link Face's CSV export (its PascalCase names, its order, see
``name_map.ARKIT_52``). Live Link Face appends nine head and eye rotation columns; this writer
has no head pose and stops at the 52 blendshapes, and the reader ignores any extra columns.

Timecodes come in two forms, one per file:

* ``HH:MM:SS:FF.mmm``, as Live Link Face and this writer use: FF is the frame within the second at
  the timecode's frame rate, and ``.mmm`` (optional) the sub-frame part in thousandths of a
  frame (always ``.000`` from this writer, whose rows fall on frames; Live Link Face records
  about 60 rows a second against a 30 fps timecode, so half its rows are at ``.500``). The rate
  is given, or read as the largest FF + 1, which needs a take of at least a second.
* ``HH:MM:SS.mmm``: seconds with their decimal part, no frame field.

A drop-frame timecode (``HH:MM:SS;FF``) is refused: its frame numbers skip, which the plain
count would turn into a drift of 3.6 s an hour. A take that runs past midnight wraps its
timecode to 00:00:00, and the reader unwraps it. Every ARKit column must be present.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lipsync_studio.core.timing import frame_times, resample
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError
from lipsync_studio.io.atomic import atomic_write_text
from lipsync_studio.io.export.name_map import ARKIT_52, arkit_name, to_arkit

logger = logging.getLogger(__name__)

CSV_COLUMNS: tuple[str, ...] = tuple(n[0].upper() + n[1:] for n in ARKIT_52)
"""The 52 blendshape columns as Live Link Face spells them (``EyeBlinkLeft`` ...)."""

_FRAME_TIMECODE = re.compile(r"^\s*(\d+):(\d{1,2}):(\d{1,2}):(\d+)(?:\.(\d+))?\s*$")
_SECONDS_TIMECODE = re.compile(r"^\s*(\d+):(\d{1,2}):(\d{1,2})\.(\d+)\s*$")
_DROP_FRAME = re.compile(r"^\s*\d+:\d{1,2}:\d{1,2};\d+")
DAY_SECONDS = 86400.0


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


@dataclass(frozen=True)
class TakeCurves:
    """The weights of a Live Link Face CSV as recorded, row by row.

    Attributes
    ----------
    times : np.ndarray [shape=(N,)], seconds from the first row, increasing
    weights : np.ndarray [shape=(N, 52)], in ``ARKIT_52`` order, as written (not clipped)
    rate : float or None, the timecode's frame rate (None for timecodes in seconds)
    """

    times: np.ndarray
    weights: np.ndarray
    rate: float | None


def _timecode_fields(code: str, where: str) -> tuple[int, int, int, int | None, float]:
    """(hours, minutes, seconds, frame or None, fraction) of either timecode form."""
    match = _FRAME_TIMECODE.match(code)
    if match is not None:
        h, m, s, f = (int(match.group(i)) for i in range(1, 5))
        return h, m, s, f, float("0." + (match.group(5) or "0"))
    match = _SECONDS_TIMECODE.match(code)
    if match is not None:
        h, m, s = (int(match.group(i)) for i in range(1, 4))
        return h, m, s, None, float("0." + match.group(4))
    if _DROP_FRAME.match(code):
        raise ExportError(
            f"{where}: timecode {code!r} is drop-frame (HH:MM:SS;FF), whose frame numbers skip; "
            "record the take with a non-drop-frame timecode"
        )
    raise ExportError(f"{where}: timecode {code!r} is neither HH:MM:SS:FF[.mmm] nor HH:MM:SS.mmm")


def _seconds(
    fields: list[tuple[int, int, int, int | None, float]], fps: float | None, path: Path
) -> tuple[np.ndarray, float | None]:
    """Each row's time of day in seconds, and the timecode's frame rate (None in seconds form)."""
    if len({f[3] is None for f in fields}) > 1:
        raise ExportError(f"{path}: its timecodes mix HH:MM:SS:FF and HH:MM:SS.mmm; a take uses one form")
    clock = np.array([h * 3600 + m * 60 + s for h, m, s, _, _ in fields], dtype=np.float64)
    if fields[0][3] is None:
        return clock + np.array([f[4] for f in fields]), None
    frames = np.array([f[3] for f in fields], dtype=np.float64) + np.array([f[4] for f in fields])
    top = max(int(f[3] or 0) for f in fields)
    if fps is None:
        if len(set(clock.tolist())) < 2:
            raise ExportError(
                f"{path}: the take is shorter than a second, so its frame rate cannot be read from "
                "the timecodes; pass fps explicitly"
            )
        rate = float(top + 1)
    else:
        rate = float(fps)
        if top >= rate:
            raise ExportError(f"{path}: a timecode has frame {top}, which a {rate:g} fps timecode cannot")
    return clock + frames / rate, rate


def read_take(path: str | Path, *, fps: float | None = None) -> TakeCurves:
    """Read a Live Link Face CSV: every row's time and its 52 ARKit weights.

    Parameters
    ----------
    path : the CSV file
    fps : frame rate of ``HH:MM:SS:FF`` timecodes; None reads it as the largest FF + 1 (which
        needs a take of at least a second)

    Raises
    ------
    ExportError
        when the file is not such a CSV, saying which row: no ``Timecode,BlendShapeCount``
        header, ARKit columns missing, a row shorter than the header, a value that is not a
        finite number, a timecode of neither form or drop-frame, or time not increasing.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError as e:
        raise ExportError(f"CSV {p} does not exist; check the path") from e
    except (OSError, UnicodeDecodeError) as e:
        raise ExportError(f"cannot read CSV {p}: {e}") from e
    numbered = enumerate(csv.reader(io.StringIO(text)), start=1)
    rows = [(n, row) for n, row in numbered if any(c.strip() for c in row)]
    if not rows:
        raise ExportError(f"CSV {p} is empty")
    header = [h.strip() for h in rows[0][1]]
    if len(header) < 3 or header[0].lower() != "timecode" or header[1].lower() != "blendshapecount":
        raise ExportError(
            f"{p}: not a Live Link Face CSV: its header must start with Timecode,BlendShapeCount, "
            f"got {','.join(header[:3])}; give the CSV the app wrote for the take"
        )
    columns: dict[str, int] = {}
    for i, h in enumerate(header[2:], start=2):
        name = arkit_name(h)
        if name is not None and name not in columns:
            columns[name] = i
    missing = [n for n in ARKIT_52 if n not in columns]
    if missing:
        raise ExportError(
            f"{p}: {len(missing)} of the 52 ARKit blendshape columns are missing "
            f"({', '.join(missing[:4])}{'...' if len(missing) > 4 else ''})"
        )
    order = [columns[n] for n in ARKIT_52]
    if len(rows) < 2:
        raise ExportError(f"CSV {p} has a header and no rows of weights")
    fields, values = [], []
    for line, row in rows[1:]:
        if len(row) < len(header):
            raise ExportError(f"{p}, line {line}: {len(row)} fields, the header has {len(header)}")
        fields.append(_timecode_fields(row[0], f"{p}, line {line}"))
        try:
            values.append([float(row[i]) for i in order])
        except ValueError as e:
            raise ExportError(f"{p}, line {line}: a blendshape value is not a number ({e})") from e
    weights = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(weights)):
        raise ExportError(f"{p}: holds NaN or infinite blendshape values")
    seconds, rate = _seconds(fields, fps, p)
    # A take that runs past midnight wraps its timecode.
    seconds = np.where(seconds < seconds[0] - DAY_SECONDS / 2, seconds + DAY_SECONDS, seconds)
    steps = np.diff(seconds)
    if np.any(steps <= 0):
        line = rows[1 + int(np.argmax(steps <= 0)) + 1][0]
        raise ExportError(f"{p}, line {line}: its timecode does not come after the row before it")
    return TakeCurves(times=seconds - seconds[0], weights=weights, rate=rate)


def read_csv(path: str | Path, *, fps: float | None = None) -> WeightTrack:
    """Read a Live Link Face CSV into a WeightTrack on the 52 ARKit names.

    Parameters
    ----------
    path : the CSV file
    fps : frame rate of ``HH:MM:SS:FF`` timecodes, as for :func:`read_take`

    Returns
    -------
    WeightTrack with names ``ARKIT_52`` (camelCase) and weights (T, 52) clipped to [0, 1], at
    the rate of the rows rounded to a whole rate (the timecode's rate for this writer's files,
    about 60 for Live Link Face's). Rows that are not evenly spaced (a capture that dropped
    some) are interpolated onto frames k / rate, counted as ``core.timing.frame_times`` does.
    """
    take = read_take(path, fps=fps)
    t, weights = take.times, take.weights
    if len(t) > 1:
        rate = _row_rate(t)
    elif take.rate is not None:
        rate = take.rate
    else:
        raise ExportError(f"{path}: one row with its timecode in seconds holds no frame rate")
    if len(t) > 1 and not np.allclose(np.diff(t), 1.0 / rate, atol=0.25 / rate):
        logger.info("%s: uneven timecodes; interpolating onto a %g fps grid", path, rate)
        weights = resample(weights, t, frame_times(t[-1] + 1.0 / rate, rate))
    return WeightTrack(fps=rate, names=ARKIT_52, weights=np.clip(weights, 0.0, 1.0), head={"name": "arkit52"})


def _row_rate(times: np.ndarray) -> float:
    """Rows a second over the take, rounded to a whole rate, a gap of a few rows' length
    counting as that many (``times`` (N,), N >= 2, increasing; timecodes are rounded to a
    thousandth, so one step alone is not precise enough)."""
    steps = np.diff(times)
    intervals = np.maximum(np.round(steps / np.median(steps)), 1.0).sum()
    return float(max(1, round(intervals / (times[-1] - times[0]))))
