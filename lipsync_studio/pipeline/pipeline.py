"""One pipeline for the CLI, the GUI and the tests: audio -> MFCC -> GMM -> PCA -> weights.

``Pipeline`` binds a trained model to a head. It converts a whole file (batch), or streams
blocks of samples frame by frame (live), with the same numbers either way for the causal methods.

Shape units: reconstructed shapes s_t and the speaker neutral live in the shape model's aligned
frame (image pixels, y down, the corpus's mean size); the key shapes K are expressed in the
same frame, so eq. 12 reads ||K b - (s_t - s_neutral)||^2 + beta ||b||^2 in pixels^2.
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.config import MOUTH_PREFIXES, ConvertConfig, RestGateConfig, SolverConfig
from lipsync_studio.core.blendshape_solver import BlendshapeSolver
from lipsync_studio.core.features import MFCCExtractor, StreamingMFCC
from lipsync_studio.core.head import Head
from lipsync_studio.core.key_shapes import KeyShapes, key_shapes
from lipsync_studio.core.model import AudioVisualModel, StreamingConverter
from lipsync_studio.core.rest_gate import RestGate
from lipsync_studio.core.shape_model import ShapeModel
from lipsync_studio.core.timing import interpolate_track, mfcc_frame_times
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ParameterError
from lipsync_studio.io.audio import Audio, AudioInfo, audio_info, iter_audio_blocks, load_audio

logger = logging.getLogger(__name__)

WEIGHT_CHUNK = 4096
LONG_AUDIO_SECONDS = 300.0
"""Files longer than this are read block by block: their MFCCs, not their samples, are kept."""


def one_blas_thread() -> contextlib.AbstractContextManager[Any]:
    """BLAS limited to one thread, for conversion. Its products are small ((T, D) by (D, D) per
    mixture component, D at most a few tens), so BLAS's worker threads mostly wait on each other;
    and when the other core is busy (the app drawing, another job) they made a 60 s conversion
    about 8 times slower (``lipsync bench``: realtime_factor against
    realtime_factor_blas_threads)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def output_frame_times(seconds: float, fps: float) -> np.ndarray:
    """One output frame per 1/fps s of audio: frame i at i / fps, [shape=(round(seconds*fps),)]."""
    return np.arange(max(int(round(seconds * fps)), 1)) / fps


def resample_to_times(values: np.ndarray, source_times: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of (T, F) ``values`` at ``times``, holding the end values outside."""
    if values.shape[0] == 0:
        return np.zeros((len(times), values.shape[1]))
    return np.stack([np.interp(times, source_times, values[:, j]) for j in range(values.shape[1])], axis=1)


@dataclass
class Conversion:
    """The result of converting one clip with one method.

    Attributes
    ----------
    pca : np.ndarray [shape=(T, K)], at ``fps``
    weights : np.ndarray [shape=(T, J)], at ``fps``

    Landmark shapes are not kept (an hour of them is 120 MB); ``Pipeline.shapes(pca)`` gives them.
    """

    method: str
    fps: float
    pca: np.ndarray
    weights: np.ndarray


class Pipeline:
    """A trained model bound to a head.

    Parameters
    ----------
    model : AudioVisualModel
    head : Head or None
        Needed for landmarks models (weights come from the solver); a features model's
        visual features are the weights themselves.
    """

    def __init__(self, model: AudioVisualModel, head: Head | None = None, *, model_path: str = "") -> None:
        self.model = model
        self.head = head
        self.model_path = model_path
        self.extractor = MFCCExtractor(model.feature_config)
        self.key_shapes: KeyShapes | None = None
        self.solver: BlendshapeSolver | None = None
        self.neutral_shape: np.ndarray | None = None
        if isinstance(model.visual_model, ShapeModel):
            # The neutral as the 10-coefficient shape model sees it: s_t - s_neutral then lies in
            # the PCA subspace, and the neutral's out-of-subspace detail cannot leak into weights.
            self.neutral_shape = model.visual_model.inverse_transform(model.neutral_coefficients[None])[0]
        if self.neutral_shape is not None and head is not None:
            lm = head.landmark_vertices
            self.key_shapes = key_shapes(head.landmarks_3d(), head.deltas[:, lm, :], self.neutral_shape)
            self.solver = BlendshapeSolver(self.key_shapes.K, self.key_shapes.active)
        self._solvers: dict[str, BlendshapeSolver] = {"all": self.solver} if self.solver else {}

    @classmethod
    def load(
        cls,
        model: str | Path | None = None,
        head: str | Path | Head | None = None,
        *,
        voice: str | Path | None = None,
    ) -> Pipeline:
        """The bundled model and head by default, or the given files; ``voice`` a calibration
        from ``lipsync adapt`` for this model."""
        from lipsync_studio.data.heads import load_head
        from lipsync_studio.io.model_file import load_model
        from lipsync_studio.io.voice_file import load_voice
        from lipsync_studio.resources import default_model_path

        path = Path(model) if model else default_model_path()
        av = load_model(path)
        if voice is not None:
            av = load_voice(voice, av)
        # A features model's weights are its own channels, so it needs a head only when one is
        # asked for (to export onto it); a landmarks model always has one (the bundled default).
        if isinstance(head, Head):
            the_head: Head | None = head
        elif av.kind == "landmarks" or head is not None:
            the_head = load_head(head)
        else:
            the_head = None
        return cls(av, the_head, model_path=str(path))

    def with_model(self, model: AudioVisualModel) -> Pipeline:
        """This pipeline with another version of its model (a voice calibration of it, which may
        put it on the speaker's own face), on the same head and shape model."""
        mine, theirs = self.model.visual_model, model.visual_model
        if theirs is not mine and not np.array_equal(theirs.components_, mine.components_):
            raise ParameterError("a calibrated model must keep its shape model; calibrate this model's")
        return Pipeline(model, self.head, model_path=self.model_path)

    def calibrate(self, audio: list[Audio], *, relevance: float | None = None) -> AudioVisualModel:
        """This pipeline's model calibrated to the voice of ``audio``
        (``pipeline.calibration.calibrate_voice``: warp, feature transform and audio means).

        Parameters
        ----------
        audio : recordings of one voice at the model's rate; 20 s or more adapts well
        """
        from lipsync_studio.core.adapt import RELEVANCE
        from lipsync_studio.pipeline.calibration import calibrate_voice

        signals = [a.samples for a in audio]
        return calibrate_voice(self.model, signals, relevance=RELEVANCE if relevance is None else relevance)

    def calibrated_to_file(self, path: str | Path) -> Pipeline:
        """This pipeline calibrated to the voice of the file at ``path`` itself (offline, where
        the whole file is known), or unchanged, with a log line, if it is too short for that."""
        from lipsync_studio.core.adapt import MIN_SECONDS

        audio = load_audio(path, self.model.feature_config.sample_rate)
        if audio.seconds < MIN_SECONDS:
            logger.info("%s: %.1f s is too short to calibrate to; not calibrated", path, audio.seconds)
            return self
        calibrated = self.with_model(self.calibrate([audio]))
        calibrated.model.meta["voice"]["path"] = str(path)
        return calibrated

    @property
    def voice(self) -> dict[str, Any]:
        """What the model's voice calibration says (seconds of speech, file), or {} if none."""
        return dict(self.model.meta.get("voice", {}))

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the weight channels."""
        if self.model.kind == "features":
            return self.model.feature_names or tuple(f"f{i}" for i in range(len(self.model.neutral)))
        if self.head is None:
            return ()
        return self.head.blendshape_names

    def solver_for(self, config: SolverConfig) -> BlendshapeSolver:
        """The solver over ``config.shapes``: every active shape, or only the jaw and mouth ones."""
        if self.solver is None:
            raise ParameterError("a head is needed to turn a landmarks model's output into weights")
        solver = self._solvers.get(config.shapes)
        if solver is None:
            allowed = np.array([n.lower().startswith(MOUTH_PREFIXES) for n in self.names])
            if not allowed.any():
                raise ParameterError(
                    f"head {self.head.name if self.head else '?'} has no jaw or mouth blendshapes "
                    f"(names starting with {' or '.join(MOUTH_PREFIXES)}); use shapes 'all'"
                )
            solver = self._solvers[config.shapes] = self.solver.restricted(allowed)
        return solver

    # -- batch ----------------------------------------------------------------------------------
    def mfcc(self, audio: Audio) -> np.ndarray:
        """MFCCs [shape=(T, 13)] at 100 fps."""
        return self.extractor(audio.samples)

    def shapes(self, pca: np.ndarray) -> np.ndarray | None:
        """Aligned shapes s_t [shape=(T, 68, 2)] from PCA coefficients, or None for features."""
        if isinstance(self.model.visual_model, ShapeModel):
            return self.model.visual_model.inverse_transform(pca)
        return None

    def weights(self, pca: np.ndarray, solver: SolverConfig) -> np.ndarray:
        """Blendshape weights [shape=(T, J)] in [0, 1] for PCA coefficients [shape=(T, K)]."""
        if self.model.kind == "features":
            return np.clip(self.model.visual_model.inverse_transform(pca), 0.0, 1.0)
        # In chunks, so an hour of frames never holds more than a chunk of shapes; the paper
        # solver's warm start carries across chunk boundaries.
        solver_obj = self.solver_for(solver)
        stream = solver_obj.stream(solver) if solver.solver != "qp" else None
        out = np.empty((len(pca), solver_obj.n_blendshapes))
        for start in range(0, len(pca), WEIGHT_CHUNK):
            shapes = self.model.visual_model.inverse_transform(pca[start : start + WEIGHT_CHUNK])
            out[start : start + WEIGHT_CHUNK] = solver_obj.solve(
                shapes - self.neutral_shape, solver, start=stream
            )
        return out

    def rest_gate(self, config: RestGateConfig) -> RestGate:
        fc = self.model.feature_config
        return RestGate(config, n_mels=fc.n_mels, frame_rate=fc.frame_rate)

    def gate_towards_neutral(self, pca: np.ndarray, gate: np.ndarray) -> np.ndarray:
        """y_n + g_t (y_t - y_n): the rest gate applied to PCA coefficients [shape=(T, K)]."""
        neutral = self.model.neutral_coefficients
        return neutral + gate[:, None] * (pca - neutral)

    def convert_mfcc(self, mfcc: np.ndarray, seconds: float, config: ConvertConfig) -> Conversion:
        """Convert MFCCs to PCA and weights at ``config.fps`` (with the rest gate if enabled)."""
        with one_blas_thread():
            return self._convert_mfcc(mfcc, seconds, config)

    def _convert_mfcc(self, mfcc: np.ndarray, seconds: float, config: ConvertConfig) -> Conversion:
        pca100 = self.model.convert(mfcc, config.method, config.history, articulation=config.articulation)
        if config.rest_gate.enabled and len(mfcc):
            pca100 = self.gate_towards_neutral(pca100, self.rest_gate(config.rest_gate)(mfcc[:, 0]))
        times = output_frame_times(seconds, config.fps)
        pca = resample_to_times(pca100, mfcc_frame_times(len(mfcc), self.model.feature_config), times)
        if len(mfcc) == 0:
            pca[:] = self.model.neutral_coefficients
        weights = (
            self.weights(pca, config.solver)
            if (self.solver or self.model.kind == "features")
            else np.zeros((len(pca), 0))
        )
        return Conversion(config.method, config.fps, pca, weights)

    def convert_audio(self, audio: Audio, config: ConvertConfig) -> Conversion:
        return self.convert_mfcc(self.mfcc(audio), audio.seconds, config)

    def track(self, conversion: Conversion, audio: Audio | AudioInfo, config: ConvertConfig) -> WeightTrack:
        """Package a conversion as a WeightTrack with provenance."""
        return WeightTrack(
            fps=config.fps,
            names=self.names,
            weights=conversion.weights,
            pca=conversion.pca,
            audio={
                "path": audio.path,
                "sample_rate": audio.source_rate,
                "seconds": round(audio.seconds, 6),
            },
            model=self.model_info(),
            head=self.head_info(),
            params={
                "method": config.method,
                "beta": config.solver.beta,
                "r": config.solver.r,
                "history": config.history or self.model.history,
                "articulation": config.articulation,
                "max_iter": config.solver.max_iter,
                "solver": config.solver.solver,
                "shapes": config.solver.shapes,
            },
        )

    def convert_file(self, path: str | Path, config: ConvertConfig | None = None) -> WeightTrack:
        """Read an audio file and convert it: the whole of ``lipsync convert``'s work.

        Files longer than ``LONG_AUDIO_SECONDS`` are read in blocks through the streaming MFCC
        extractor (the same frames as the batch path), so memory grows with the MFCCs
        (13 values per 10 ms) rather than with the samples.
        """
        config = config or ConvertConfig()
        info = audio_info(path)
        if info is not None and info.seconds > LONG_AUDIO_SECONDS:
            mfcc = self.mfcc_from_blocks(path)
            return self.track(self.convert_mfcc(mfcc, info.seconds, config), info, config)
        audio = load_audio(path, self.model.feature_config.sample_rate)
        return self.track(self.convert_audio(audio, config), audio, config)

    def mfcc_from_blocks(self, path: str | Path) -> np.ndarray:
        """MFCCs [shape=(T, 13)] of a file read block by block."""
        features = StreamingMFCC(self.model.feature_config)
        _, blocks = iter_audio_blocks(path, self.model.feature_config.sample_rate)
        parts = [features.push(block) for block in blocks]
        return np.vstack(parts) if parts else np.zeros((0, self.model.feature_config.n_mfcc))

    def model_info(self) -> dict[str, Any]:
        meta = self.model.meta
        return {
            "path": self.model_path,
            "kind": self.model.kind,
            "corpus": meta.get("corpus", ""),
            "mixtures": meta.get("mixtures"),
            "aux_mixtures": meta.get("aux_mixtures"),
            "histories": list(self.model.histories),
            "voice": self.voice,
        }

    def head_info(self) -> dict[str, Any]:
        if self.head is None:
            return {}
        return {
            "name": self.head.name,
            "source": self.head.source,
            "vertices": self.head.n_vertices,
        }

    # -- ground truth ---------------------------------------------------------------------------
    def truth_pca(self, audio_path: str | Path, times: np.ndarray) -> np.ndarray | None:
        """PCA coefficients of the tracked visual track beside ``audio_path`` at ``times``.

        Returns None when there is no ``<utt>.npz`` of the model's kind beside the audio.
        Frames outside the finite part of the track hold the nearest finite frame.
        """
        npz = Path(audio_path).with_suffix(".npz")
        if not npz.is_file():
            return None
        key = "landmarks" if self.model.kind == "landmarks" else "features"
        with np.load(npz, allow_pickle=False) as data:
            if key not in data.files or "fps" not in data.files:
                return None
            track = np.asarray(data[key], dtype=np.float64)
            fps = float(np.asarray(data["fps"]).reshape(-1)[0])
        valid = np.all(np.isfinite(track.reshape(len(track), -1)), axis=1)
        if not valid.any():
            return None
        coeffs = np.full((len(track), self.model.visual_model.n_components_), np.nan)
        coeffs[valid] = self.model.visual_model.transform(track[valid])
        out, mask = interpolate_track(coeffs, fps, valid, times)
        idx = np.nonzero(mask)[0]
        if len(idx) == 0:
            return None
        nearest = idx[np.clip(np.searchsorted(idx, np.arange(len(times))), 0, len(idx) - 1)]
        out[~mask] = out[nearest[~mask]]
        return out

    def truth_track(
        self, audio_path: str | Path, fps: float, solver: SolverConfig | None = None
    ) -> WeightTrack | None:
        """The ground-truth weights of a corpus utterance, solved by the same solver."""
        import soundfile as sf

        seconds = sf.info(str(audio_path)).duration
        times = output_frame_times(seconds, fps)
        pca = self.truth_pca(audio_path, times)
        if pca is None:
            return None
        weights = self.weights(pca, solver or SolverConfig())
        return WeightTrack(
            fps=fps,
            names=self.names,
            weights=weights,
            pca=pca,
            audio={"path": str(audio_path), "seconds": seconds},
            model=self.model_info(),
            head=self.head_info(),
            params={"method": "truth"},
        )

    # -- streaming ------------------------------------------------------------------------------
    def stream(self, config: ConvertConfig | None = None) -> StreamingSession:
        return StreamingSession(self, config or ConvertConfig())


class StreamingSession:
    """Live causal conversion: ``push(block)`` returns the PCA and weights of completed frames.

    Frames come at the MFCC rate (100 fps). The ``'paper'`` and ``'lbfgs'`` solvers are
    warm-started from the previous frame; ``'qp'`` solves each frame alone.
    """

    def __init__(self, pipeline: Pipeline, config: ConvertConfig) -> None:
        self.pipeline = pipeline
        self.config = config
        self.features = StreamingMFCC(pipeline.model.feature_config)
        self.converter: StreamingConverter = pipeline.model.streaming(
            config.method, config.history, articulation=config.articulation
        )
        self._solver = pipeline.solver_for(config.solver).stream(config.solver) if pipeline.solver else None
        self._gate = pipeline.rest_gate(config.rest_gate) if config.rest_gate.enabled else None

    @property
    def frames_emitted(self) -> int:
        return self.features.frames_emitted

    def reset(self) -> None:
        self.features.reset()
        self.converter.reset()
        if self._gate:
            self._gate.reset()
        if self._solver:
            self._solver.reset()

    def push(self, block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Samples at 16 kHz [shape=(n,)] -> (pca [shape=(k, K)], weights [shape=(k, J)])."""
        mfcc = self.features.push(block)
        k = len(mfcc)
        model = self.pipeline.model
        pca = np.empty((k, model.visual_model.n_components_))
        weights = np.zeros((k, len(self.pipeline.names)))
        for i in range(k):
            pca[i] = self.converter.step(mfcc[i])
            if self._gate is not None:
                g = np.array([self._gate.step(mfcc[i, 0])])
                pca[i] = self.pipeline.gate_towards_neutral(pca[i][None], g)[0]
            weights[i] = self.frame_weights(pca[i])
        return pca, weights

    def frame_weights(self, pca: np.ndarray) -> np.ndarray:
        model = self.pipeline.model
        if model.kind == "features":
            return np.clip(model.visual_model.inverse_transform(pca[None])[0], 0.0, 1.0)
        if self._solver is None:
            return np.zeros(0)
        delta = model.visual_model.inverse_transform(pca[None])[0] - self.pipeline.neutral_shape
        return self._solver.step(delta.reshape(-1))
