"""The app's state in one place: the parameters, the model, the clip, its results and the
microphone. Every change goes through a setter here and is announced by a signal.

Widgets write here and follow the signals; controllers turn changes into work (with frozen
configs) and put what the work returns back here. Nothing else holds a copy: the attributes are
read-only properties. Defaults come from ``lipsync_studio.config`` only.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
from PySide6.QtCore import QObject, Signal

from lipsync_studio.config import COMPARE_METHODS, MOUTH_PREFIXES, ConvertConfig, SolverConfig
from lipsync_studio.errors import ParameterError
from lipsync_studio.pipeline.compare import ClipResult
from lipsync_studio.pipeline.live import BLOCK_MS_CHOICES, default_block_ms
from lipsync_studio.ui.microphone import Microphone

if TYPE_CHECKING:
    from lipsync_studio.core.gmm import JointGMM
    from lipsync_studio.io.audio import Audio
    from lipsync_studio.pipeline.pipeline import Pipeline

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
    """Parameters, the model, the clip, its results and the microphone.

    Signals
    -------
    conversionChanged() : method, L or articulation changed: the clip must be converted again
    solverChanged() : beta, r, max_iter, solver or shapes changed: re-solve the weights only
    compareChanged(bool)
    loopChanged(bool)
    outputChanged(str), inputChanged(str) : the sound device chosen ("" for none)
    devicesChanged() : the lists of sound devices were read again
    blockChanged(int) : the live input block, in ms, for the next recording
    choicesChanged() : what can be chosen changed: methods, L values, channels (a model loaded,
        or a new L trained)
    selectionChanged() : plotted PCA coefficients or weight names
    loadingChanged(bool) : a model and head are being loaded on a thread (conversions wait)
    pipelineChanged() : a model and head were loaded; ``pipeline`` is the model as trained
    calibrationChanged(object) : the active calibration changed: what it came from (the
        calibrated model's ``meta["voice"]``: seconds, path, files), {} for the model as trained
    audioChanged(str) : another clip was opened: its path (no results until it converts)
    converted(object) : a conversion of the open clip arrived: the ``Audio`` it converted
    resultsChanged() : ``results`` were replaced or their weights re-solved
    positionChanged(float) : playhead in seconds
    playingChanged(bool) : playback started or stopped
    liveFrame(object) : weights [shape=(J,)] of the latest live (recorded) frame
    """

    conversionChanged = Signal()
    solverChanged = Signal()
    compareChanged = Signal(bool)
    loopChanged = Signal(bool)
    outputChanged = Signal(str)
    inputChanged = Signal(str)
    devicesChanged = Signal()
    blockChanged = Signal(int)
    choicesChanged = Signal()
    selectionChanged = Signal()
    loadingChanged = Signal(bool)
    pipelineChanged = Signal()
    calibrationChanged = Signal(object)
    audioChanged = Signal(str)
    converted = Signal(object)
    resultsChanged = Signal()
    positionChanged = Signal(float)
    playingChanged = Signal(bool)
    liveFrame = Signal(object)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._convert = ConvertConfig()
        self._compare = False
        self._loop = False
        self._outputs: tuple[str, ...] = ()
        self._inputs: tuple[str, ...] = ()
        self._output_device = ""
        self._input_device = ""
        self._block_ms = default_block_ms()
        self._selected_pca: list[int] = list(DEFAULT_PCA)
        self._selected_weights: list[str] = []
        self._loading = False
        self._trained: Pipeline | None = None
        self._pipeline: Pipeline | None = None
        self._audio_path = ""
        self._audio: Audio | None = None
        self._results: ClipResult | None = None
        self._position = 0.0
        self._playing = False
        self.microphone = Microphone(self)
        """The input device's one user at a time (recording, or a voice calibration)."""

    # -- read-only views -------------------------------------------------------------------------
    @property
    def convert_config(self) -> ConvertConfig:
        """The frozen config conversions run with."""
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

    @property
    def compare(self) -> bool:
        return self._compare

    @property
    def loop(self) -> bool:
        return self._loop

    @property
    def outputs(self) -> tuple[str, ...]:
        """The output devices found (names)."""
        return self._outputs

    @property
    def inputs(self) -> tuple[str, ...]:
        return self._inputs

    @property
    def output_device(self) -> str:
        return self._output_device

    @property
    def input_device(self) -> str:
        return self._input_device

    @property
    def block_ms(self) -> int:
        return self._block_ms

    @property
    def selected_pca(self) -> list[int]:
        return list(self._selected_pca)

    @property
    def selected_weights(self) -> list[str]:
        return list(self._selected_weights)

    @property
    def loading(self) -> bool:
        return self._loading

    @property
    def pipeline(self) -> Pipeline | None:
        """What conversions use: the loaded model as trained, or its active calibration."""
        return self._pipeline

    @property
    def trained_pipeline(self) -> Pipeline | None:
        """The loaded model as trained (what a calibration or a new L starts from)."""
        return self._trained

    @property
    def calibrated(self) -> bool:
        return self._pipeline is not None and self._pipeline is not self._trained

    @property
    def calibration(self) -> dict[str, Any]:
        """What the active calibration came from ({} for the model as trained)."""
        return self._pipeline.voice if self.calibrated and self._pipeline is not None else {}

    @property
    def names(self) -> tuple[str, ...]:
        """The head's channels (the weights' columns)."""
        return self._pipeline.names if self._pipeline is not None else ()

    @property
    def methods(self) -> tuple[str, ...]:
        return self._pipeline.model.methods if self._pipeline is not None else ()

    @property
    def histories(self) -> tuple[int, ...]:
        """The L values the model has a principal GMM for."""
        return self._pipeline.model.histories if self._pipeline is not None else ()

    @property
    def n_pca(self) -> int:
        """PCA coefficients the model converts to (10 before a model is loaded)."""
        return self._pipeline.model.visual_model.n_components_ if self._pipeline is not None else 10

    @property
    def audio_path(self) -> str:
        """The open clip ("" for none); it may not have converted yet."""
        return self._audio_path

    @property
    def audio(self) -> Audio | None:
        """The open clip's samples, once it converted (what Play plays and exports export)."""
        return self._audio

    @property
    def results(self) -> ClipResult | None:
        return self._results

    @property
    def position(self) -> float:
        return self._position

    @property
    def playing(self) -> bool:
        return self._playing

    def shown_methods(self) -> list[str]:
        """The heads drawn: the current method, or conventional | proposed (| truth) to compare."""
        if not self._compare:
            return [self.method]
        shown = [m for m in COMPARE_METHODS if m in self.methods]
        if self._results is not None and self._results.has_truth:
            shown.append("truth")
        return shown

    def frame_index(self, seconds: float | None = None) -> int:
        """The result frame shown at ``seconds`` (default: the playhead)."""
        if self._results is None or self._results.n_frames == 0:
            return 0
        t = self._position if seconds is None else seconds
        return int(np.clip(round(t * self._results.fps), 0, self._results.n_frames - 1))

    def frame_weights(self) -> list[np.ndarray]:
        """Weights [shape=(J,)] of each shown head at the playhead."""
        if self._results is None:
            return []
        i = self.frame_index()
        return [self._results.weights[m][i] for m in self.shown_methods() if m in self._results.weights]

    # -- parameters: validate, store, signal ---------------------------------------------------
    def set_method(self, method: str) -> None:
        if method == self.method:
            return
        if self.methods and method not in self.methods:
            raise ParameterError(f"this model has no {method} method; it has {', '.join(self.methods)}")
        self._convert = dataclasses.replace(self._convert, method=method)
        self.conversionChanged.emit()

    def set_history(self, history: int) -> None:
        """L for the proposed method; one the model lacks is trained first (``training.py``)."""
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

    def set_solver(self, **changes: float | int | str) -> None:
        """Change beta, r, max_iter, solver or shapes; raises ParameterError for a bad value."""
        solver = dataclasses.replace(self._convert.solver, **changes)  # type: ignore[arg-type]
        if solver == self._convert.solver:
            return
        self._convert = dataclasses.replace(self._convert, solver=solver)
        self.solverChanged.emit()

    def set_compare(self, on: bool) -> None:
        if on == self._compare:
            return
        self._compare = on
        self.compareChanged.emit(on)

    def set_loop(self, on: bool) -> None:
        if on == self._loop:
            return
        self._loop = on
        self.loopChanged.emit(on)

    def set_output_device(self, name: str) -> None:
        if name == self._output_device:
            return
        self._output_device = name
        self.outputChanged.emit(name)

    def set_input_device(self, name: str) -> None:
        if name == self._input_device:
            return
        self._input_device = name
        self.inputChanged.emit(name)

    def set_devices(
        self, outputs: list[str], inputs: list[str], *, preferred: tuple[str, str] = ("", "")
    ) -> None:
        """The sound devices found. The (output, input) ``preferred`` (the ones remembered from
        the last run) are chosen when they are there, else the ones chosen now, else the first."""
        self._outputs, self._inputs = tuple(outputs), tuple(inputs)
        old = self._output_device, self._input_device
        self._output_device, self._input_device = (
            next((name for name in (want, current) if name and name in found), found[0] if found else "")
            for want, current, found in zip(preferred, old, (self._outputs, self._inputs), strict=True)
        )
        self.devicesChanged.emit()
        if self._output_device != old[0]:
            self.outputChanged.emit(self._output_device)
        if self._input_device != old[1]:
            self.inputChanged.emit(self._input_device)

    def set_block_ms(self, block_ms: int) -> None:
        """The live input block for the next recording, one of ``BLOCK_MS_CHOICES``."""
        if block_ms not in BLOCK_MS_CHOICES:
            raise ParameterError(
                f"the live block must be one of {', '.join(map(str, BLOCK_MS_CHOICES))} ms, got {block_ms}"
            )
        if block_ms == self._block_ms:
            return
        self._block_ms = int(block_ms)
        self.blockChanged.emit(self._block_ms)

    def set_selection(self, *, pca: list[int] | None = None, weights: list[str] | None = None) -> None:
        if pca is not None:
            self._selected_pca = sorted(set(pca))
        if weights is not None:
            self._selected_weights = [n for n in self.names if n in set(weights)]
        self.selectionChanged.emit()

    # -- the model -----------------------------------------------------------------------------
    def set_loading(self, on: bool) -> None:
        if on == self._loading:
            return
        self._loading = on
        self.loadingChanged.emit(on)

    def set_pipeline(self, pipeline: Pipeline) -> None:
        """A model and head were loaded: conversions use the model as trained from now on, and
        the load in flight is over. Choices the new model lacks fall back to its own (its first
        method, its L); results for another head's channels are dropped."""
        self._trained = self._pipeline = pipeline
        m = pipeline.model
        method = self.method if self.method in m.methods else (m.methods[0] if m.methods else "proposed")
        history = self.history if self.history in m.histories else m.history
        self._convert = dataclasses.replace(self._convert, method=method, history=history)
        names = pipeline.names
        self._selected_weights = [n for n in self._selected_weights if n in names] or (
            default_weight_selection(names)
        )
        stale = self._results is not None and any(
            w.shape[1] != len(names) for w in self._results.weights.values()
        )
        if stale:
            self._results = None
        was_loading, self._loading = self._loading, False
        self.choicesChanged.emit()
        self.selectionChanged.emit()
        self.pipelineChanged.emit()
        if was_loading:
            self.loadingChanged.emit(False)
        if stale:
            self.resultsChanged.emit()

    def set_calibration(self, calibrated: Pipeline | None) -> None:
        """Convert with ``calibrated`` (the loaded model calibrated to a voice:
        ``trained_pipeline.with_model(...)``) or, with None, with the model as trained."""
        if self._trained is None:
            raise ParameterError("no model is loaded yet to calibrate")
        target = calibrated if calibrated is not None else self._trained
        if target is self._pipeline:
            return
        if calibrated is not None:
            _carry_new_histories(self._trained, calibrated)
        self._pipeline = target
        self.calibrationChanged.emit(self.calibration)

    def add_principal(self, trained_for: Pipeline, history: int, gmm: JointGMM) -> bool:
        """A principal GMM for L = ``history`` was trained for the model of ``trained_for``.

        It is installed there (``ProposedConverter.add_principal`` replaces the dict of principal
        GMMs rather than changing it, so a conversion running meanwhile is unaffected) and, when
        that is the loaded model, in its active calibration too, listening with the trained means
        as ``load_voice`` does for an L trained after a calibration; L is then offered
        (``choicesChanged``). Returns False when another model was loaded meanwhile: the GMM
        stays with the model it was trained for. Raises a LipsyncError for a GMM that does not
        fit the model.
        """
        proposed = trained_for.model.proposed
        if proposed is None:
            raise ParameterError("this model has no proposed method to train an L for")
        proposed.add_principal(history, gmm)
        if trained_for is not self._trained:
            return False
        active = self._pipeline.model.proposed if self._pipeline is not None else None
        if active is not None and active is not proposed:
            active.add_principal(history, gmm)
        self.choicesChanged.emit()
        return True

    # -- the clip and its results --------------------------------------------------------------
    def set_audio(self, path: str) -> None:
        """Open the clip at ``path``: it has no samples or results here until it converts, and
        the playhead goes back to its start."""
        self._audio_path = path
        self._audio = None
        self._results = None
        self._position = 0.0
        self.audioChanged.emit(path)
        self.positionChanged.emit(0.0)

    def set_results(self, results: ClipResult, audio: Audio) -> None:
        """A conversion of the open clip: its samples and what the plots and heads show."""
        self._audio, self._results = audio, results
        self.converted.emit(audio)
        self.resultsChanged.emit()

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Replace the weights of the current results after a re-solve (same frames)."""
        if self._results is None:
            return
        self._results = dataclasses.replace(self._results, weights=dict(self._results.weights) | weights)
        self.resultsChanged.emit()

    def set_position(self, seconds: float) -> None:
        self._position = max(float(seconds), 0.0)
        self.positionChanged.emit(self._position)

    def set_playing(self, on: bool) -> None:
        if on == self._playing:
            return
        self._playing = on
        self.playingChanged.emit(on)

    def show_live_frame(self, weights: np.ndarray) -> None:
        """The newest frame [shape=(J,)] of the live conversion of a recording."""
        self.liveFrame.emit(weights)


def _carry_new_histories(source: Pipeline, target: Pipeline) -> None:
    """Principal GMMs ``source`` has for an L that ``target`` lacks (trained while ``target`` was
    being calibrated), so that every L offered keeps working in the calibration."""
    have, want = source.model.proposed, target.model.proposed
    if have is None or want is None:
        return
    for history, gmm in have.principal_gmms.items():
        if history not in want.principal_gmms:
            want.add_principal(history, gmm)
