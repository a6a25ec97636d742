"""Batches of dialogue lines: a manifest or folder in, one set of exports per line, resumable.

``manifest`` reads the lines and their per-line settings, ``keys`` hashes what each line's
outputs depend on and keeps the record of finished lines, ``worker`` converts one line
wherever it runs, and ``runner`` puts them together on the backend of ``--scheduler``
(``pipeline.cluster``) and writes the outputs and the report.
"""

from __future__ import annotations

from lipsync_studio.pipeline.batch.keys import Digests, content_key
from lipsync_studio.pipeline.batch.manifest import (
    AUDIO_SUFFIXES,
    BatchLine,
    LineSettings,
    lines_from_files,
    read_lines,
)
from lipsync_studio.pipeline.batch.runner import (
    SHIP_MODES,
    BatchResult,
    LineReport,
    run_batch,
    write_report,
)

BATCH_SOLVER = "qp"
"""The solver ``lipsync batch`` uses unless told (``--solver``): the exact box QP of eq. 12.
Line by line it costs no more CPU than the paper's sigmoid solver, and usually less
(``lipsync bench --batch`` measures both; docs/measurements.md has the figures that chose it),
and its weights are the minimiser the paper's solver approaches. ``lipsync convert`` keeps the
paper solver, so a file converted there matches the GUI."""

__all__ = [
    "BATCH_SOLVER",
    "AUDIO_SUFFIXES",
    "SHIP_MODES",
    "BatchLine",
    "BatchResult",
    "Digests",
    "LineReport",
    "LineSettings",
    "content_key",
    "lines_from_files",
    "read_lines",
    "run_batch",
    "write_report",
]
