"""Work off the GUI thread: conversion and re-solving, live conversion, and the jobs a child
process does (a new L trained, a new speaker trained or adapted).

Each worker is a ``QThread`` whose ``run`` only calls the pipeline and emits results; the
signals are queued to slots on the main thread, which alone touches widgets and GL. Requests to
the conversion worker go through a mailbox where the latest request of each kind wins, so a
slider dragged across its range re-solves only as often as the solver keeps up.
"""

from __future__ import annotations

import gc
import logging
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from PySide6.QtCore import QObject, QThread, Signal

from lipsync_studio.config import ConvertConfig, SolverConfig
from lipsync_studio.errors import Cancelled, LipsyncError
from lipsync_studio.io.audio import Audio, load_audio
from lipsync_studio.io.audio_device import Recorder
from lipsync_studio.pipeline.child_job import Progress
from lipsync_studio.pipeline.compare import convert_clip
from lipsync_studio.pipeline.pipeline import Pipeline, StreamingSession

logger = logging.getLogger(__name__)

GIL_SWITCH_SECONDS = 0.0005
"""How long a busy worker may keep the GIL when the GUI thread wants it (Python's default: 5 ms).

The solver is many small numpy calls in a Python loop, so the conversion worker holds the GIL
almost all the time. Every PySide call the GUI thread makes releases the GIL and must win it
back, waiting up to the interval each time: with the default a slot making a few Qt calls waits
tens of ms while a clip converts. At 0.5 ms the wait is bounded by about that a call, for a few
percent of worker speed (docs/gui-performance.md).
"""


def share_gil_with_the_gui() -> None:
    """Shorten the GIL switch interval for this process (see ``GIL_SWITCH_SECONDS``)."""
    if sys.getswitchinterval() > GIL_SWITCH_SECONDS:
        sys.setswitchinterval(GIL_SWITCH_SECONDS)


def resolve_clip(
    pipeline: Pipeline, pca: dict[str, np.ndarray], solver: SolverConfig
) -> dict[str, np.ndarray]:
    """Weights of every track for new solver settings (eq. 12-14), no reconversion."""
    return {m: pipeline.weights(p, solver) for m, p in pca.items()}


@dataclass(frozen=True)
class ConvertRequest:
    """Convert ``path`` (or the given ``audio``) with ``config``; ``generation`` orders requests."""

    generation: int
    pipeline: Pipeline
    path: str
    config: ConvertConfig
    audio: Audio | None = None


@dataclass(frozen=True)
class SolveRequest:
    """Re-solve the weights of ``pca`` for ``solver``; ``basis`` is the conversion it belongs to."""

    generation: int
    basis: int
    pipeline: Pipeline
    pca: dict[str, np.ndarray]
    solver: SolverConfig


WARM_UP_SECONDS = 0.5
"""Length of the silent clip converted once per pipeline before any real request."""


def freeze_startup_objects() -> None:
    """Move every object alive now out of the garbage collector's reach (``gc.freeze``).

    After start-up the process holds a great many objects (Qt wrappers, scipy, scikit-learn,
    numba, the model); a full collection walks them all, for longer than the event loop may
    wait, on whichever thread happens to allocate, which is often the GUI thread
    (docs/gui-performance.md). Frozen, they are never scanned again; objects made later are
    collected as usual. Call once the model is loaded and warmed up.
    """
    gc.freeze()


class PipelineWorker(QThread):
    """Converts clips and re-solves weights, newest request first, on its own thread.

    Signals
    -------
    converted(int, object, object) : generation, Audio, ClipResult
    solved(int, int, object) : generation, basis generation, dict method -> weights
    failed(str) : an error message a person can act on
    busy(bool)
    warmedUp() : the warm-up conversion (see ``warm_up``) is done
    """

    converted = Signal(int, object, object)
    warmedUp = Signal()
    solved = Signal(int, int, object)
    failed = Signal(str)
    busy = Signal(bool)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("lipsync-pipeline-worker")
        self._lock = threading.Condition()
        self._convert: ConvertRequest | None = None
        self._solve: SolveRequest | None = None
        self._warm_up: Pipeline | None = None
        self._stopping = False
        self.warm_ups_done = 0

    def warm_up(self, pipeline: Pipeline) -> None:
        """Convert a short silent clip with ``pipeline`` when idle, emitting nothing.

        The first conversion in a process imports librosa's numba code and compiles it, work
        that holds the GIL for longer than the event loop may wait; done at start-up, it does
        not stall the window when the user opens a file.
        """
        with self._lock:
            self._warm_up = pipeline
            self._lock.notify()

    def request_convert(self, request: ConvertRequest) -> None:
        with self._lock:
            self._convert = request
            self._solve = None
            self._lock.notify()

    def request_solve(self, request: SolveRequest) -> None:
        with self._lock:
            self._solve = request
            self._lock.notify()

    def stop(self) -> None:
        """Finish the current job, drop pending ones, and end the thread."""
        with self._lock:
            self._stopping = True
            self._convert = self._solve = None
            self._lock.notify()
        self.wait()

    def run(self) -> None:
        while True:
            with self._lock:
                while (
                    not self._stopping
                    and self._convert is None
                    and self._solve is None
                    and self._warm_up is None
                ):
                    self._lock.wait()
                if self._stopping:
                    return
                job: ConvertRequest | SolveRequest | Pipeline | None = (
                    self._convert or self._solve or self._warm_up
                )
                if isinstance(job, ConvertRequest):
                    self._convert = None
                elif isinstance(job, SolveRequest):
                    self._solve = None
                else:
                    self._warm_up = None
            if isinstance(job, Pipeline):
                self._run_warm_up(job)
                self.warm_ups_done += 1
                self.warmedUp.emit()
                continue
            self.busy.emit(True)
            try:
                if isinstance(job, ConvertRequest):
                    start = time.perf_counter()
                    audio = job.audio or load_audio(job.path, job.pipeline.model.feature_config.sample_rate)
                    result = convert_clip(job.pipeline, audio, job.config)
                    logger.info(
                        "converted %s (%.1f s) in %.2f s",
                        job.path,
                        audio.seconds,
                        time.perf_counter() - start,
                    )
                    self.converted.emit(job.generation, audio, result)
                elif isinstance(job, SolveRequest):
                    weights = resolve_clip(job.pipeline, job.pca, job.solver)
                    self.solved.emit(job.generation, job.basis, weights)
            except LipsyncError as exc:
                self.failed.emit(str(exc))
            except Exception as exc:  # noqa: BLE001 - shown to the user, logged with traceback
                logger.exception("conversion failed")
                self.failed.emit(f"conversion failed: {exc!r} (see the log file)")
            finally:
                self.busy.emit(False)

    @staticmethod
    def _run_warm_up(pipeline: Pipeline) -> None:
        rate = pipeline.model.feature_config.sample_rate
        silence = Audio(np.zeros(int(WARM_UP_SECONDS * rate), np.float32), rate, rate, 1, "")
        start = time.perf_counter()
        try:
            methods = pipeline.model.methods
            method = "proposed" if "proposed" in methods or not methods else methods[0]
            convert_clip(pipeline, silence, ConvertConfig(method=method, history=pipeline.model.history))
        except LipsyncError as exc:
            # A real conversion will report the same problem to the user.
            logger.info("warm-up conversion failed: %s", exc)
        logger.info("warm-up conversion took %.2f s", time.perf_counter() - start)


class LiveWorker(QThread):
    """Causal conversion of a recording as it is made (the streaming session's ``push``).

    Signals
    -------
    frames(object, float) : weights [shape=(J,)] of the newest frame, compute ms per block
    failed(str)
    """

    frames = Signal(object, float)
    failed = Signal(str)

    def __init__(self, recorder: Recorder, session: StreamingSession, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("lipsync-live-worker")
        self.recorder = recorder
        self.session = session
        self.frames_converted = 0
        self.blocks = 0
        self.compute_seconds = 0.0

    def run(self) -> None:
        try:
            for block in self.recorder.live_blocks():
                if block is None:
                    continue
                start = time.perf_counter()
                _, weights = self.session.push(block)
                elapsed = time.perf_counter() - start
                self.blocks += 1
                self.compute_seconds += elapsed
                self.frames_converted += len(weights)
                if len(weights):
                    self.frames.emit(weights[-1].copy(), 1000.0 * elapsed)
        except LipsyncError as exc:
            self.failed.emit(str(exc))
        except Exception as exc:  # noqa: BLE001 - shown to the user, logged with traceback
            logger.exception("live conversion failed")
            self.failed.emit(f"live conversion failed: {exc!r} (see the log file)")


ChildJob = Callable[[Progress, Callable[[], bool]], object]
"""job(progress, should_stop) -> result: a ``pipeline`` function whose work a child process does
(``pipeline.child_job.run_in_child``), such as ``build_speaker_in_child``."""


class ChildJobWorker(QThread):
    """Runs one ``ChildJob`` and reports; the work is in the child, so this thread only waits on
    its pipe and neither holds the GIL nor competes with the event loop.

    Signals
    -------
    progress(str, int, int) : stage, done, total
    done(object) : what the job returned
    failed(str) : a message naming the file and the reason
    cancelled() : ``cancel`` stopped it (the child is gone, and what it made with it)
    """

    progress = Signal(str, int, int)
    done = Signal(object)
    failed = Signal(str)
    cancelled = Signal()

    def __init__(self, job: ChildJob, what: str, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("lipsync-child-job-worker")
        self.job, self.what = job, what
        self._stop = threading.Event()

    def cancel(self) -> None:
        self._stop.set()

    def run(self) -> None:
        try:
            result = self.job(self.progress.emit, self._stop.is_set)
        except Cancelled:
            self.cancelled.emit()
        except LipsyncError as exc:
            self.failed.emit(str(exc))
        except Exception as exc:  # noqa: BLE001 - shown to the user, logged with traceback
            logger.exception("%s failed", self.what)
            self.failed.emit(f"{self.what} failed: {exc!r} (see the log file)")
        else:
            self.done.emit(result)
