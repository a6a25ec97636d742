"""L retraining: switching to an L the model has, or training its principal GMM in a child
process (``pipeline.retrain.ensure_history_in_child`` on a ``ChildJobWorker``) with progress and
Cancel, then putting it into the state on the main thread."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from PySide6.QtCore import QObject, Signal

from lipsync_studio.errors import LipsyncError
from lipsync_studio.pipeline.retrain import ensure_history_in_child
from lipsync_studio.ui.controls import ConversionSection
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.workers import ChildJobWorker

if TYPE_CHECKING:
    from lipsync_studio.core.gmm import JointGMM
    from lipsync_studio.pipeline import Pipeline


class TrainingController(QObject):
    """Owns at most one retraining worker at a time (``retrain``, for the pipeline and L in
    ``training``).

    The worker only waits for the child, which trains (or reads the cache) and returns the GMM;
    this main-thread object puts it into the state (``AppState.add_principal``), which installs
    it in the model it was trained for, so a conversion running meanwhile is unaffected.

    Parameters
    ----------
    state : the app state: the model as trained, its L values, the current L
    section : the Conversion section (its L box and the training bar)
    feedback : where errors and news go
    cache_dir : where new L values are cached (None: the user data folder)
    retrain_options : other keyword arguments for ``ensure_history_in_child``

    Signals
    -------
    trainingDone(int) : L is trained (or loaded from the cache) and is now the current L
    """

    trainingDone = Signal(int)

    def __init__(
        self,
        state: AppState,
        section: ConversionSection,
        feedback: Feedback,
        *,
        cache_dir: Path | None = None,
        retrain_options: dict[str, object] | None = None,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.state, self.section, self.feedback = state, section, feedback
        self.retrain_options = {**(retrain_options or {}), "cache_dir": cache_dir}
        self.retrain: ChildJobWorker | None = None
        self.training: tuple[Pipeline, int] | None = None
        section.historyChosen.connect(self.choose)
        section.cancelTrainingRequested.connect(self.cancel)

    def choose(self, text: str) -> None:
        """Switch L: at once if the model has it, else train it on a worker (with progress)."""
        state, feedback = self.state, self.feedback
        if not text:
            return
        pipeline = state.trained_pipeline
        if pipeline is None:
            feedback.error("the model is still loading; choose L again once it is")
            return
        try:
            history = int(text)
        except ValueError:
            feedback.error(f"L must be a whole number, got {text!r}")
            self.section.sync()
            return
        if history < 1:
            feedback.error(f"L must be at least 1, got {history}")
            self.section.sync()
            return
        if history in state.histories:
            state.set_history(history)
            return
        if self.training is not None:
            feedback.error(f"already training L={self.training[1]}; wait or cancel it first")
            return
        # Trained for the model as trained, not a voice calibration of it (its cache is that
        # model's); a calibration gets the new L too (AppState.add_principal).
        options = self.retrain_options

        def job(progress: Any, should_stop: Any) -> object:
            return ensure_history_in_child(
                pipeline.model_path,
                pipeline.model,
                history,
                progress=progress,
                should_stop=should_stop,
                **options,  # type: ignore[arg-type]
            )

        self.training = (pipeline, history)
        self.retrain = ChildJobWorker(job, f"training L={history}", self)
        self.retrain.progress.connect(self.section.show_training)
        self.retrain.done.connect(self._trained)
        self.retrain.failed.connect(self._failed)
        self.retrain.cancelled.connect(self._cancelled)
        self.retrain.finished.connect(self._finished)
        self.section.show_training("starting", 0, 1)
        feedback.status(f"training a principal GMM for L={history} in the background…")
        self.retrain.start()

    def cancel(self) -> None:
        if self.retrain is not None:
            self.retrain.cancel()

    def _trained(self, result: object) -> None:
        """``result``: (the principal GMM, whether EM ran now rather than the cache answering)."""
        if self.training is None:
            return
        pipeline, history = self.training
        gmm, trained = cast("tuple[JointGMM, bool]", result)
        try:
            current = self.state.add_principal(pipeline, history, gmm)
        except LipsyncError as exc:
            self._failed(str(exc))
            return
        if not current:
            return  # another model was opened meanwhile; the GMM stays with its own
        self.state.set_history(history)
        self.feedback.status(f"L={history} {'trained and cached' if trained else 'loaded from cache'}", 8000)
        self.trainingDone.emit(history)

    def _failed(self, text: str) -> None:
        self.feedback.error(text)
        self.section.sync()

    def _cancelled(self) -> None:
        if self.training is not None:
            self.feedback.status(f"training L={self.training[1]} cancelled", 8000)
        self.section.sync()

    def _finished(self) -> None:
        worker, self.retrain, self.training = self.retrain, None, None
        self.section.hide_training()
        if worker is not None:
            worker.deleteLater()

    def shutdown(self) -> None:
        """Cancel a training in flight and wait for its thread to end."""
        if self.retrain is not None:
            self.retrain.cancel()
            self.retrain.wait()
