"""The resumable batch: keys first, then only the lines that changed, on any joblib backend.

1. Every line's content key is computed here (``keys``); a line whose record matches is
   skipped, a line whose files cannot be read is failed, without any worker.
2. The rest run as ``worker.convert_line`` tasks on the backend of ``--scheduler``
   (``cluster.compute_backend``). Results are consumed as they finish, in any order.
3. Each finished line's files and record are written here, as one atomic unit
   (``io.atomic.all_or_nothing``), the record last: a record exists only for a whole output.
4. A worker that dies takes only its unfinished lines: they are submitted again (Dask
   reschedules them itself; joblib's local pool is rebuilt and the remaining lines resubmitted).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lipsync_studio.config import SCHEDULERS, check_scheduler
from lipsync_studio.errors import LipsyncError, ParameterError
from lipsync_studio.io.atomic import all_or_nothing, atomic_write_bytes, atomic_write_text
from lipsync_studio.io.export import EXPORT_SUFFIX, NameMap, read_name_map
from lipsync_studio.pipeline.batch.keys import (
    Digests,
    content_key,
    is_current,
    read_record,
    record_path,
)
from lipsync_studio.pipeline.batch.manifest import BatchLine
from lipsync_studio.pipeline.batch.worker import LineOutcome, LineTask, ModelPayload, convert_line
from lipsync_studio.pipeline.cluster import Backend, check_reachable, compute_backend

logger = logging.getLogger(__name__)

Progress = Callable[[int, int, str], None]

SHIP_MODES = ("path", "scatter")

WORKER_DEATHS_ALLOWED = 3
"""Times the local pool may lose a worker before the remaining lines are reported as failed."""


@dataclass(frozen=True)
class LineReport:
    """One row of the batch report.

    ``status`` is "converted", "skipped" (its record matched: unchanged since the last run) or
    "failed" (``error`` says why); ``seconds`` is the line's audio length.
    """

    line: int
    name: str
    audio: str
    status: str
    seconds: float | None = None
    outputs: tuple[str, ...] = ()
    error: str = ""


@dataclass
class BatchResult:
    """The rows of every line, in manifest order, and how the batch ran."""

    rows: list[LineReport]
    scheduler: str = SCHEDULERS[0]
    workers: int = 1
    wall_seconds: float = 0.0
    backend_seconds: float = 0.0
    """Of ``wall_seconds``, the time to start (or join) the backend, before the first task."""
    first_line_seconds: float | None = None
    """From the start to the first line written: start-up, hashing and each worker's model load."""
    counts: dict[str, int] = field(default_factory=dict)

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.rows)

    @property
    def audio_seconds(self) -> float:
        """Seconds of audio of the lines converted in this run."""
        return sum(r.seconds or 0.0 for r in self.rows if r.status == "converted")


def run_batch(
    lines: Sequence[BatchLine],
    out_dir: str | Path,
    *,
    scheduler: str = SCHEDULERS[0],
    jobs: int = 0,
    ship: str = "path",
    report: str | Path | None = None,
    progress: Progress | None = None,
) -> BatchResult:
    """Convert every line whose outputs are missing or out of date; skip the rest.

    Parameters
    ----------
    lines : from ``manifest.read_lines`` or ``manifest.lines_from_files``
    out_dir : OUT_DIR; each line writes ``OUT_DIR/<name>.<suffix>`` per format
    scheduler : "none", "local" or "tcp://HOST:PORT" (``cluster.compute_backend``)
    jobs : local processes, or LocalCluster workers; 0 is one per core
    ship : "path" (workers read the audio and model files by their paths: a shared file
        system) or "scatter" (each model is sent to every worker once, the audio with its line)
    report : a ``.csv`` or ``.json`` file for the report, or None
    progress : called (done, total, name) as lines finish

    Raises
    ------
    ParameterError
        for a bad ``ship``, or a scheduler that is malformed, unreachable or without workers,
        before any line is converted.
    """
    if ship not in SHIP_MODES:
        raise ParameterError(f"--ship must be one of {', '.join(SHIP_MODES)}, got {ship!r}")
    if report is not None and Path(report).suffix.lower() not in (".csv", ".json"):
        raise ParameterError(f"--report must end in .csv or .json, got {Path(report).name}")
    check_scheduler(scheduler)
    if scheduler not in SCHEDULERS:
        check_reachable(scheduler)
    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[int, LineReport] = {}
    todo: list[tuple[BatchLine, str, str]] = []
    digests = Digests()
    name_maps: dict[Path, NameMap] = {}
    for line in lines:
        try:
            key, model_digest = content_key(line, digests)
            nm = line.settings.name_map
            if nm is not None and nm not in name_maps:
                name_maps[nm] = read_name_map(nm)
        except LipsyncError as exc:
            rows[line.index] = _failed(line, str(exc))
            continue
        record = read_record(out, line.name)
        if is_current(record, key, out):
            assert record is not None
            rows[line.index] = LineReport(
                line.index, line.name, str(line.audio), "skipped", record.get("seconds"),
                tuple(str(out / o) for o in record["outputs"]),
            )  # fmt: skip
        else:
            todo.append((line, key, model_digest))
    payloads: dict[str, ModelPayload] = {}
    if ship == "scatter" and scheduler != "none":
        for line, _, digest in todo:
            if digest not in payloads:
                payloads[digest] = ModelPayload(digest, digests.read_model(line.settings.model))

    def task(line: BatchLine, digest: str) -> LineTask:
        nm = line.settings.name_map
        return LineTask(
            line=line,
            model_digest=digest,
            model=payloads.get(digest),
            audio=line.audio.read_bytes() if payloads else None,
            name_map=name_maps[nm] if nm is not None else None,
        )

    by_index = {line.index: (line, key) for line, key, _ in todo}
    backend = Backend(scheduler=scheduler, n_jobs=0, workers=0)
    backend_seconds = 0.0
    first_line: float | None = None
    with ExitStack() as stack:
        if todo:
            # Nothing to do starts no cluster: a rerun of a finished batch takes only the hashing.
            t0 = time.perf_counter()
            backend = stack.enter_context(
                compute_backend(scheduler, jobs=jobs, scatter=list(payloads.values()))
            )
            backend_seconds = time.perf_counter() - t0
        pending = {line.index: (line, key, digest) for line, key, digest in todo}
        deaths = 0
        while pending:
            try:
                for outcome in _run(list(pending.values()), task, backend.n_jobs):
                    line, key = by_index[outcome.index]
                    rows[line.index] = _finish(out, line, key, outcome)
                    if first_line is None:
                        first_line = time.perf_counter() - start
                    del pending[outcome.index]
                    if progress:
                        progress(len(todo) - len(pending), len(todo), line.name)
            except Exception as exc:
                if not _is_worker_death(exc):
                    raise
                deaths += 1
                logger.warning("a worker died (%s); resubmitting %d lines", exc, len(pending))
                if deaths > WORKER_DEATHS_ALLOWED:
                    for line, _, _ in pending.values():
                        rows[line.index] = _failed(line, f"{line.audio}: its worker died ({exc})")
                    break
    result = BatchResult(
        rows=[rows[line.index] for line in lines],
        scheduler=scheduler,
        workers=backend.workers,
        wall_seconds=time.perf_counter() - start,
        backend_seconds=backend_seconds,
        first_line_seconds=first_line,
    )
    result.counts = {s: result.count(s) for s in ("converted", "skipped", "failed")}
    if report is not None:
        write_report(result, report)
    return result


def _run(
    pending: list[tuple[BatchLine, str, str]], task: Callable[[BatchLine, str], LineTask], n_jobs: int
) -> Iterator[LineOutcome]:
    from joblib import Parallel, delayed

    pool = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
    return pool(delayed(convert_line)(task(line, digest)) for line, _, digest in pending)


def _is_worker_death(exc: BaseException) -> bool:
    from joblib.externals.loky.process_executor import TerminatedWorkerError

    if isinstance(exc, TerminatedWorkerError):
        return True
    try:
        from distributed import KilledWorker
    except ImportError:
        return False
    return isinstance(exc, KilledWorker)


def _failed(line: BatchLine, error: str) -> LineReport:
    return LineReport(line.index, line.name, str(line.audio), "failed", error=error)


def _finish(out: Path, line: BatchLine, key: str, outcome: LineOutcome) -> LineReport:
    """Write a converted line's files and then its record, as one unit; or report its failure."""
    if outcome.error is not None:
        return _failed(line, outcome.error)
    names = [f"{line.name}{EXPORT_SUFFIX[fmt]}" for fmt in outcome.files]
    record = {"key": key, "audio": str(line.audio), "seconds": outcome.seconds, "outputs": names}
    try:
        record_path(out, line.name).parent.mkdir(parents=True, exist_ok=True)
        (out / line.name).parent.mkdir(parents=True, exist_ok=True)
        with all_or_nothing():
            for name, data in zip(names, outcome.files.values(), strict=True):
                atomic_write_bytes(out / name, data)
            atomic_write_text(record_path(out, line.name), json.dumps(record))
    except (LipsyncError, OSError) as exc:
        return _failed(line, str(exc))
    return LineReport(
        line.index, line.name, str(line.audio), "converted", outcome.seconds,
        tuple(str(out / n) for n in names),
    )  # fmt: skip


REPORT_FIELDS = ("line", "name", "audio", "status", "seconds", "outputs", "error")


def write_report(result: BatchResult, path: str | Path) -> Path:
    """Write the report as CSV (one row a line, outputs joined by ';') or JSON (with a summary).

    Raises
    ------
    ParameterError
        for a suffix other than .csv or .json; ``ExportError`` when it cannot be written.
    """
    p = Path(path)
    if p.suffix.lower() == ".json":
        doc = {
            "summary": result.counts | {"audio_seconds": round(result.audio_seconds, 3)},
            "scheduler": result.scheduler,
            "workers": result.workers,
            "wall_seconds": round(result.wall_seconds, 3),
            "lines": [asdict(r) | {"outputs": list(r.outputs)} for r in result.rows],
        }
        return atomic_write_text(p, json.dumps(doc, indent=1))
    if p.suffix.lower() != ".csv":
        raise ParameterError(f"--report must end in .csv or .json, got {p.name}")
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=REPORT_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in result.rows:
        row = asdict(r)
        row["outputs"] = ";".join(r.outputs)
        row["seconds"] = "" if r.seconds is None else f"{r.seconds:.3f}"
        writer.writerow(row)
    return atomic_write_text(p, text.getvalue())
