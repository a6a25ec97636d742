"""Conversion: the state's changes turned into requests to the ``PipelineWorker`` (with frozen
configs), and what the worker returns put back into the state.

Another clip, method, L, articulation, calibration or model converts the clip again; other solver
settings re-solve the weights of the trajectories already converted. The changes of one turn of
the event loop make one request (a model loaded with the remembered method and L is converted
once, not once for each); each request carries a generation number, and only the newest one's
results are kept.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, QTimer

from lipsync_studio.io.audio import Audio
from lipsync_studio.pipeline.compare import ClipResult
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.pacing import RedrawPacer
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.workers import ConvertRequest, PipelineWorker, SolveRequest


class ConversionController(QObject):
    """Asks the worker to convert or re-solve, newest request first, and installs the results.

    Parameters
    ----------
    state : the app state: the pipeline, the clip, the parameters and the results
    worker : the thread that converts
    feedback : where errors and news go
    pacer : the window's redraw pacer (the news of a conversion waits for its tick)
    """

    def __init__(
        self,
        state: AppState,
        worker: PipelineWorker,
        feedback: Feedback,
        pacer: RedrawPacer,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.state, self.worker, self.feedback, self.pacer = state, worker, feedback, pacer
        self._generation = 0
        self._result_generation = -1
        self._solve_generation = 0
        self._deferred = False
        self._convert_soon = QTimer(self)
        self._convert_soon.setSingleShot(True)
        self._convert_soon.setInterval(0)
        self._convert_soon.timeout.connect(self._send_convert)
        for signal in (state.audioChanged, state.conversionChanged, state.calibrationChanged):
            signal.connect(self.request_convert)
        state.solverChanged.connect(self.request_solve)
        state.pipelineChanged.connect(self._pipeline_changed)
        state.loadingChanged.connect(self._loading_changed)
        worker.converted.connect(self._converted)
        worker.solved.connect(self._solved)
        worker.failed.connect(feedback.error)

    @property
    def generation(self) -> int:
        """Conversions asked for so far (the newest is the one whose results are kept)."""
        return self._generation

    @property
    def result_generation(self) -> int:
        """The generation whose results the state holds (-1 before the first)."""
        return self._result_generation

    def request_convert(self, *_: object) -> None:
        """Convert the open clip with the state's pipeline and config, at the next turn of the
        event loop (after a load in flight); the results of any earlier request are not kept."""
        if self.state.audio_path:
            self._generation += 1
            self._convert_soon.start()

    def _send_convert(self) -> None:
        state = self.state
        if not state.audio_path:
            return
        if state.pipeline is None or state.loading:
            self._deferred = True
            return
        self._deferred = False
        same_clip = state.audio is not None and state.audio.path == state.audio_path
        self.worker.request_convert(
            ConvertRequest(
                self._generation,
                state.pipeline,
                state.audio_path,
                state.convert_config,
                state.audio if same_clip else None,
            )
        )

    def request_solve(self) -> None:
        """Re-solve the weights of the results shown for the state's solver settings."""
        results, pipeline = self.state.results, self.state.pipeline
        if pipeline is None or results is None:
            return
        self._solve_generation += 1
        self.worker.request_solve(
            SolveRequest(
                self._solve_generation,
                self._result_generation,
                pipeline,
                dict(results.pca),
                self.state.solver,
            )
        )

    def _pipeline_changed(self) -> None:
        pipeline = self.state.pipeline
        if pipeline is not None:
            self.worker.warm_up(pipeline)
        self.request_convert()

    def _loading_changed(self, loading: bool) -> None:
        if not loading and self._deferred:
            self.request_convert()

    def _converted(self, generation: int, audio: Audio, result: ClipResult) -> None:
        if generation != self._generation:
            return
        self._result_generation = generation
        message = f"converted {Path(audio.path).name}: {audio.seconds:.2f} s, {result.n_frames} frames"
        # Each redraw on its own pacer tick: this line, the waveform, the plots, the head.
        self.pacer.schedule("status", lambda: self.feedback.status(message, 5000))
        self.state.set_results(result, audio)

    def _solved(self, generation: int, basis: int, weights: dict[str, np.ndarray]) -> None:
        if generation != self._solve_generation or basis != self._result_generation:
            return
        self.state.set_weights(weights)
