"""File > New speaker from videos…: adapt the loaded model to the speaker (about 1-5 minutes of
video) or train a model of their own (20 minutes or more), in a child process with a bar per
stage and Cancel.

Adapt is ``pipeline.adapt_speaker.adapt_speaker_in_child``: the videos are tracked into the
user cache (a tracked corpus folder is taken as it is), the model as trained is adapted, and the
voice file written to ``<data>/voices`` becomes the active calibration
(``AppState.set_calibration``, as loading a voice file does). Train is
``pipeline.new_speaker.build_speaker_in_child``: the held-out table is shown and the window
loads the model (``speakerMade``). Both run on a ``workers.ChildJobWorker``, which only waits on
the child's pipe, so the event loop never waits on tracking, adaptation or EM.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from PySide6.QtCore import QObject, Signal
from PySide6.QtWidgets import QWidget

from lipsync_studio.config import TrainConfig
from lipsync_studio.errors import LipsyncError
from lipsync_studio.pipeline.adapt_speaker import (
    AdaptResult,
    adapt_speaker_in_child,
    check_voice_name,
    default_name,
)
from lipsync_studio.pipeline.child_job import Progress
from lipsync_studio.pipeline.new_speaker import SpeakerResult, build_speaker_in_child, check_name
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.folders import UserFolders
from lipsync_studio.ui.new_speaker_dialog import ADAPT, TRAIN, NewSpeakerDialog
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.workers import ChildJob, ChildJobWorker

logger = logging.getLogger(__name__)


class NewSpeakerController(QObject):
    """Owns the dialog and at most one ``ChildJobWorker``; says when a model or voice is made.

    ``train_config`` is what Train trains with (``TrainConfig()``; tests make it small); models,
    their corpora and voices are kept in ``folders.data``, and videos given to Adapt are tracked
    into ``tracked_cache`` (None: the user cache, as `lipsync adapt --video` does).

    Parameters
    ----------
    state : the app state: the model Adapt starts from, and where its calibration goes
    feedback : where errors and news go
    folders : where the new speaker is kept
    dialog_parent : the widget the dialog opens over

    Signals
    -------
    speakerMade(object) : the ``SpeakerResult`` of a finished Train (the main window loads its
        model onto the head shown)
    voiceMade(object) : the ``AdaptResult`` of a finished Adapt, its voice active already
    """

    speakerMade = Signal(object)
    voiceMade = Signal(object)

    def __init__(
        self,
        state: AppState,
        feedback: Feedback,
        folders: UserFolders,
        dialog_parent: QWidget,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.state, self.feedback, self.folders, self.dialog_parent = state, feedback, folders, dialog_parent
        self.dialog: NewSpeakerDialog | None = None
        self.worker: ChildJobWorker | None = None
        self.train_config = TrainConfig()
        self.tracked_cache: Path | None = None
        self.result: SpeakerResult | None = None
        self.adapted: AdaptResult | None = None

    def open_dialog(self) -> NewSpeakerDialog:
        if self.dialog is None:
            self.dialog = NewSpeakerDialog(self.dialog_parent)
            self.dialog.startRequested.connect(self.start)
            self.dialog.adaptRequested.connect(self.adapt)
            self.dialog.cancelRequested.connect(self.cancel)
        self.dialog.show()
        self.dialog.raise_()
        return self.dialog

    def start(self, videos: list[Path], name: str) -> None:
        """Train: track ``videos`` and train a model of the speaker ``name``."""
        data_dir = self.folders.data
        try:
            name = check_name(name, data_dir=data_dir)
        except LipsyncError as exc:
            self.open_dialog().show_error(str(exc))
            return
        paths, config = list(videos), self.train_config

        def job(progress: Progress, should_stop: Callable[[], bool]) -> SpeakerResult:
            return build_speaker_in_child(
                paths,
                name,
                train_config=config,
                data_dir=data_dir,
                progress=progress,
                should_stop=should_stop,
            )

        self._run(TRAIN, job, f"making speaker {name!r}", cancelled="cancelled; nothing was kept")

    def adapt(self, inputs: list[Path], name: str) -> None:
        """Adapt: track ``inputs`` (videos, folders, or a tracked corpus) and adapt the loaded
        model as trained to them; the voice, named ``name`` (or after the folder), is made active."""
        dialog = self.open_dialog()
        base = self.state.trained_pipeline
        if base is None:
            dialog.show_error("the model is still loading; adapt once it is")
            return
        data_dir, cache = self.folders.data, self.tracked_cache
        try:
            name = check_voice_name(name.strip() or default_name(inputs), data_dir=data_dir)
        except LipsyncError as exc:
            dialog.show_error(str(exc))
            return
        paths = list(inputs)

        def job(progress: Progress, should_stop: Callable[[], bool]) -> AdaptResult:
            return adapt_speaker_in_child(
                base.model,
                paths,
                name,
                data_dir=data_dir,
                cache=cache,
                progress=progress,
                should_stop=should_stop,
            )

        self._run(ADAPT, job, f"adapting to {name!r}", cancelled="cancelled; no voice was kept", base=base)

    def _run(
        self, way: str, job: ChildJob, what: str, *, cancelled: str, base: Pipeline | None = None
    ) -> None:
        dialog = self.open_dialog()
        if self.worker is not None:
            dialog.show_error("a speaker is being made already; wait or cancel it first")
            return
        dialog.reset(way)
        dialog.set_running(True)
        self.worker = ChildJobWorker(job, what, self)
        self.worker.progress.connect(dialog.show_progress)
        self.worker.done.connect(lambda result: self._done(result, base))
        self.worker.failed.connect(self._failed)
        self.worker.cancelled.connect(lambda: dialog.show_error(cancelled))
        self.worker.finished.connect(self._finished)
        self.feedback.status(f"{what}…")
        self.worker.start()

    def cancel(self) -> None:
        if self.worker is not None:
            self.worker.cancel()

    def _done(self, result: object, base: Pipeline | None) -> None:
        if isinstance(result, AdaptResult):
            self._adapted(result, base)
        elif isinstance(result, SpeakerResult):
            self.result = result
            if self.dialog is not None:
                self.dialog.show_result(result)
            self.feedback.status(f"speaker {result.name} made; loading {result.model_path.name}", 8000)
            self.speakerMade.emit(result)

    def _adapted(self, result: AdaptResult, base: Pipeline | None) -> None:
        self.adapted = result
        if base is None or base is not self.state.trained_pipeline:
            self._failed(
                f"{result.voice_path} was made for the model that was open before; "
                "load it with Voice > Load voice once that model is open again"
            )
            return
        self.state.set_calibration(base.with_model(result.adapted))
        if self.dialog is not None:
            self.dialog.show_adapted(result)
        self.feedback.status(f"adapted to {result.name}; voice saved to {result.voice_path}", 8000)
        self.voiceMade.emit(result)

    def _failed(self, text: str) -> None:
        if self.dialog is not None:
            self.dialog.show_error(text)
        self.feedback.error(text)

    def _finished(self) -> None:
        worker, self.worker = self.worker, None
        if self.dialog is not None:
            self.dialog.set_running(False)
        if worker is not None:
            worker.deleteLater()

    def shutdown(self) -> None:
        """Cancel a flow in flight and wait for its thread to end."""
        if self.worker is not None:
            self.worker.cancel()
            self.worker.wait()
