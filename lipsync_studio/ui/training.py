"""L retraining: switching to an L the model has, or training its principal GMM on a
``RetrainWorker`` with progress and cancel, then installing it on the main thread."""

from __future__ import annotations

from typing import TYPE_CHECKING

from PySide6.QtCore import QObject, Signal

from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.errors import LipsyncError
from lipsync_studio.ui.workers import RetrainWorker

if TYPE_CHECKING:
    from lipsync_studio.ui.main_window import MainWindow


class TrainingController(QObject):
    """Owns at most one ``RetrainWorker`` at a time.

    The worker only trains (or reads the cache) and emits the GMM; this main-thread object
    installs it with ``ProposedConverter.add_principal``, which replaces the model's dict of
    principal GMMs rather than changing it, so a conversion running meanwhile is unaffected.

    Signals
    -------
    trainingDone(int) : L is trained (or loaded from the cache) and is now the current L
    """

    trainingDone = Signal(int)

    def __init__(self, window: MainWindow, retrain_options: dict[str, object]) -> None:
        super().__init__(window)
        self.window = window
        self.retrain_options = retrain_options
        self.retrain: RetrainWorker | None = None
        c = window.controls
        c.train_cancel.clicked.connect(self.cancel)
        c.history.activated.connect(lambda _: self.choose(c.history_text()))
        line = c.history.lineEdit()
        if line is not None:
            line.returnPressed.connect(lambda: self.choose(c.history_text()))

    def choose(self, text: str) -> None:
        """Switch L: at once if the model has it, else train it on a worker (with progress)."""
        w = self.window
        if not text:
            return
        if w.pipeline is None:
            w.show_error("the model is still loading; choose L again once it is")
            return
        try:
            history = int(text)
        except ValueError:
            w.show_error(f"L must be a whole number, got {text!r}")
            return
        if history < 1:
            w.show_error(f"L must be at least 1, got {history}")
            return
        if history in w.pipeline.model.histories:
            w.state.set_history(history)
            w.controls.sync()
            return
        if self.retrain is not None:
            w.show_error(f"already training L={self.retrain.history}; wait or cancel it first")
            return
        # Trained for the model as trained, not a voice calibration of it (its cache is that
        # model's); a calibrated pipeline gets the new L too, in _trained.
        self.retrain = RetrainWorker(w.voice.base or w.pipeline, history, self, **self.retrain_options)
        self.retrain.progress.connect(w.controls.show_training)
        self.retrain.trained.connect(self._trained)
        self.retrain.failed.connect(self._failed)
        self.retrain.cancelled.connect(self._cancelled)
        self.retrain.finished.connect(self._finished)
        w.controls.show_training("starting", 0, 1)
        w.statusBar().showMessage(f"training a principal GMM for L={history} in the background…")
        self.retrain.start()

    def cancel(self) -> None:
        if self.retrain is not None:
            self.retrain.cancel()

    def _trained(self, history: int, gmm: JointGMM, trained: bool) -> None:
        w, worker = self.window, self.retrain
        if worker is None or worker.pipeline.model.proposed is None:
            return
        try:
            worker.pipeline.model.proposed.add_principal(history, gmm)
        except LipsyncError as exc:
            self._failed(str(exc))
            return
        if worker.pipeline is not w.pipeline and worker.pipeline is not w.voice.base:
            # Another model was opened meanwhile: the GMM stays with the model it was trained for.
            return
        w.voice.add_principal(history, gmm)
        w.state.add_history(history)
        w.state.set_history(history)
        w.controls.sync()
        w.statusBar().showMessage(
            f"L={history} {'trained and cached' if trained else 'loaded from cache'}", 8000
        )
        self.trainingDone.emit(history)

    def _failed(self, text: str) -> None:
        self.window.show_error(text)
        self.window.controls.sync()

    def _cancelled(self, history: int) -> None:
        self.window.statusBar().showMessage(f"training L={history} cancelled", 8000)
        self.window.controls.sync()

    def _finished(self) -> None:
        worker, self.retrain = self.retrain, None
        self.window.controls.hide_training()
        if worker is not None:
            worker.deleteLater()

    def shutdown(self) -> None:
        """Cancel a training in flight and wait for its thread to end."""
        if self.retrain is not None:
            self.retrain.cancel()
            self.retrain.wait()
