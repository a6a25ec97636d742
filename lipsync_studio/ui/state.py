"""The app state: the one place parameters change; every change is a signal.

Widgets write here and listen here; the main window turns changes into worker requests with
frozen configs. Defaults come from ``lipsync_studio.config`` only.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from PySide6.QtCore import QObject, Signal

from lipsync_studio.config import COMPARE_METHODS, MOUTH_PREFIXES, ConvertConfig, SolverConfig
from lipsync_studio.errors import ParameterError
from lipsync_studio.pipeline.compare import ClipResult

DEFAULT_WEIGHTS: tuple[str, ...] = ("jawOpen", "mouthClose", "mouthFunnel", "mouthPucker")
DEFAULT_PCA: tuple[int, ...] = (0, 1)


def mouth_group(names: tuple[str, ...]) -> list[str]:
    """The blendshapes that move the mouth, by name."""
    return [n for n in names if n.lower().startswith(MOUTH_PREFIXES)]


def default_weight_selection(names: tuple[str, ...]) -> list[str]:
    """A few mouth shapes to plot at first: the usual ones, or the first of the mouth group."""
    chosen = [n for n in DEFAULT_WEIGHTS if n in names]
    return chosen or mouth_group(names)[:4] or list(names[:4])


class AppState(QObject):
    """Parameters, selections and the current results.

    Signals
    -------
    audioChanged(str) : a new clip path
    conversionChanged() : method or L changed: the clip must be converted again
    solverChanged() : beta, r, max_iter or solver changed: re-solve the weights only
    compareChanged(bool)
    resultsChanged() : ``results`` was replaced or its weights re-solved
    selectionChanged() : plotted PCA coefficients or weight names
    positionChanged(float) : playhead in seconds
    liveFrame(object) : weights [shape=(J,)] of the latest live (recorded) frame
    message(str) : something to show in the status bar
    """

    audioChanged = Signal(str)
    conversionChanged = Signal()
    solverChanged = Signal()
    compareChanged = Signal(bool)
    resultsChanged = Signal()
    selectionChanged = Signal()
    positionChanged = Signal(float)
    liveFrame = Signal(object)
    message = Signal(str)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._convert = ConvertConfig()
        self.audio_path = ""
        self.compare = False
        self.loop = False
        self.position = 0.0
        self.results: ClipResult | None = None
        self.names: tuple[str, ...] = ()
        self.methods: tuple[str, ...] = ()
        self.histories: tuple[int, ...] = ()
        self.selected_pca: list[int] = list(DEFAULT_PCA)
        self.selected_weights: list[str] = []
        self.input_device = ""
        self.output_device = ""

    # -- configs handed to the workers ---------------------------------------------------------
    @property
    def convert_config(self) -> ConvertConfig:
        return self._convert

    @property
    def solver(self) -> SolverConfig:
        return self._convert.solver

    @property
    def method(self) -> str:
        return self._convert.method

    @property
    def history(self) -> int | None:
        return self._convert.history

    def shown_methods(self) -> list[str]:
        """The heads drawn: the current method, or conventional | proposed (| truth) to compare."""
        if not self.compare:
            return [self.method]
        shown = [m for m in COMPARE_METHODS if m in self.methods]
        if self.results is not None and self.results.has_truth:
            shown.append("truth")
        return shown

    # -- setters: validate, store, signal ------------------------------------------------------
    def set_model_info(
        self,
        names: tuple[str, ...],
        methods: tuple[str, ...],
        histories: tuple[int, ...],
        default_history: int,
    ) -> None:
        """Called when a model and head are loaded: what can be chosen now."""
        self.names, self.methods, self.histories = names, methods, histories
        self.selected_weights = [n for n in self.selected_weights if n in names] or default_weight_selection(
            names
        )
        method = self.method if self.method in methods else (methods[0] if methods else "proposed")
        # A history the new model has no principal GMM for falls back to the model's own L.
        history = self.history if self.history in histories else default_history
        self._convert = dataclasses.replace(self._convert, method=method, history=history)
        self.selectionChanged.emit()

    def set_audio(self, path: str) -> None:
        self.audio_path = path
        self.results = None
        self.position = 0.0
        self.audioChanged.emit(path)

    def set_method(self, method: str) -> None:
        if method == self.method:
            return
        if self.methods and method not in self.methods:
            raise ParameterError(f"this model has no {method} method; it has {', '.join(self.methods)}")
        self._convert = dataclasses.replace(self._convert, method=method)
        self.conversionChanged.emit()

    def set_history(self, history: int) -> None:
        """L for the proposed method; the main window trains it first if the model lacks it."""
        if history < 1:
            raise ParameterError(f"L must be at least 1, got {history}")
        if history == self.history:
            return
        self._convert = dataclasses.replace(self._convert, history=int(history))
        self.conversionChanged.emit()

    def set_articulation(self, amount: float) -> None:
        """The articulation post-filter's amount, 0..1 (``ConvertConfig.articulation``)."""
        config = dataclasses.replace(self._convert, articulation=float(amount))  # validates
        if config == self._convert:
            return
        self._convert = config
        self.conversionChanged.emit()

    def add_history(self, history: int) -> None:
        """A newly trained or cached L is now available."""
        if history not in self.histories:
            self.histories = tuple(sorted({*self.histories, history}))

    def set_solver(self, **changes: float | int | str) -> None:
        """Change beta, r, max_iter or solver; raises ParameterError for a bad value."""
        solver = dataclasses.replace(self._convert.solver, **changes)  # type: ignore[arg-type]
        if solver == self._convert.solver:
            return
        self._convert = dataclasses.replace(self._convert, solver=solver)
        self.solverChanged.emit()

    def set_compare(self, on: bool) -> None:
        if on == self.compare:
            return
        self.compare = on
        self.compareChanged.emit(on)

    def set_results(self, results: ClipResult) -> None:
        self.results = results
        self.resultsChanged.emit()

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Replace the weights of the current results after a re-solve (same frames)."""
        if self.results is None:
            return
        self.results = dataclasses.replace(self.results, weights=dict(self.results.weights) | weights)
        self.resultsChanged.emit()

    def set_selection(self, *, pca: list[int] | None = None, weights: list[str] | None = None) -> None:
        if pca is not None:
            self.selected_pca = sorted(set(pca))
        if weights is not None:
            self.selected_weights = [n for n in self.names if n in set(weights)]
        self.selectionChanged.emit()

    def set_position(self, seconds: float) -> None:
        self.position = max(float(seconds), 0.0)
        self.positionChanged.emit(self.position)

    def frame_index(self, seconds: float | None = None) -> int:
        """The result frame shown at ``seconds`` (default: the playhead)."""
        if self.results is None or self.results.n_frames == 0:
            return 0
        t = self.position if seconds is None else seconds
        return int(np.clip(round(t * self.results.fps), 0, self.results.n_frames - 1))

    def frame_weights(self) -> list[np.ndarray]:
        """Weights [shape=(J,)] of each shown head at the playhead."""
        if self.results is None:
            return []
        i = self.frame_index()
        return [self.results.weights[m][i] for m in self.shown_methods() if m in self.results.weights]
