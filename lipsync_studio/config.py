"""Every tunable of the pipeline, as frozen dataclasses with their defaults in one place.

Parameters flow one way: the CLI or the GUI builds a new config with ``dataclasses.replace``
and hands it to the pipeline; nothing else holds a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from urllib.parse import urlsplit

from lipsync_studio.errors import ParameterError

METHODS: tuple[str, ...] = ("conventional", "proposed", "trajectory")
"""Conversion methods: frame-wise MMSE (eq. 3-5), the paper's Markov method (eq. 6-11),
and Toda's trajectory GMM with MLPG (the non-causal baseline)."""
COMPARE_METHODS: tuple[str, ...] = ("conventional", "proposed")
"""The methods a comparison puts side by side (GUI Compare, ``lipsync render --compare``), plus truth."""

SHIPPED_HISTORIES: tuple[int, ...] = (1, 3, 5, 7, 11, 15, 21, 31)
"""Values of L for which the bundled model carries a principal GMM."""

EXPORT_FPS: tuple[float, ...] = (24.0, 25.0, 30.0, 50.0, 60.0, 100.0)

SAMPLE_RATE = 16000
"""The pipeline's audio rate in Hz: features, file reading and sound devices all run at it."""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ParameterError(message)


VTLN_WARPS: tuple[float, ...] = (0.80, 0.84, 0.88, 0.92, 0.96, 1.00, 1.04, 1.08, 1.12)
"""The vocal-tract-length warps a speaker's is chosen from (``FeatureConfig.vtln_warp``): about a
child's or a high voice's tract (0.8) to a large adult's (1.12), against the training speaker's."""

NORMALISATIONS: tuple[str, ...] = ("running_cmvn", "none")
"""Feature normalisations (``FeatureConfig.normalisation``)."""


@dataclass(frozen=True)
class FeatureConfig:
    """MFCC front end: 13 coefficients including c0, 20 ms window, 10 ms hop, causal framing.

    Frame k covers samples ``[k * hop_length, k * hop_length + win_length)`` at ``sample_rate``.

    ``normalisation`` is what the model does to the MFCCs before its GMMs see them:
    ``"running_cmvn"`` (the default) a causal running cepstral mean and variance normalisation
    over the last ``cmvn_window`` seconds (``core.features.RunningCMVN``), which makes the
    features independent of the input level and of a fixed channel; ``"none"`` the paper's
    absolute MFCCs, kept so its Fig. 5 can be reproduced.

    ``power_floor`` is added to every mel band's power before the log: about -100 dB below a
    full-scale sine, under a studio's silence even 20 dB quieter, so a quieter input keeps its
    shape instead of sinking into the floor. (Models from before this setting used 1e-7.)

    ``context_past`` (P) and ``context_ahead`` (D) frames around each normalised frame are
    stacked with it and reduced by PCA to ``context_dims`` features (``core.context``); P = D = 0
    leaves the frame alone. D > 0 adds D x 10 ms of latency, so such models convert files only;
    the default is 4 past frames to 20 features, and no look-ahead.

    ``vtln_warp`` (alpha) is a vocal-tract-length normalisation of the mel filterbank: the
    filters read the spectrum at frequencies scaled by alpha (``core.features.warp_frequencies``),
    so a voice whose formants lie higher than the training speaker's (alpha < 1) is heard where
    his lie. A model is trained at 1; a voice calibration sets its speaker's warp.
    """

    sample_rate: int = SAMPLE_RATE
    n_mfcc: int = 13
    win_length: int = 320
    hop_length: int = 160
    n_fft: int = 512
    n_mels: int = 40
    fmin: float = 20.0
    fmax: float = 7600.0
    preemphasis: float = 0.97
    log_floor: float = 1e-10
    power_floor: float = 1e-10
    normalisation: str = "running_cmvn"
    cmvn_window: float = 3.0
    cmvn_prior_frames: int = 30
    context_past: int = 4
    context_ahead: int = 0
    context_dims: int = 20
    vtln_warp: float = 1.0

    def __post_init__(self) -> None:
        _require(
            self.sample_rate >= 8000,
            f"sample_rate must be at least 8000 Hz, got {self.sample_rate}",
        )
        _require(1 <= self.n_mfcc <= self.n_mels, "n_mfcc must be between 1 and n_mels")
        _require(0 < self.hop_length <= self.win_length <= self.n_fft, "need hop <= window <= n_fft")
        _require(0.0 <= self.preemphasis < 1.0, "preemphasis must be in [0, 1)")
        _require(self.power_floor > 0, f"power_floor must be positive, got {self.power_floor}")
        _require(
            self.normalisation in NORMALISATIONS,
            f"normalisation must be one of {', '.join(NORMALISATIONS)}, got {self.normalisation!r}",
        )
        _require(self.cmvn_window * self.frame_rate >= 1, "cmvn_window must cover at least one frame")
        _require(self.cmvn_prior_frames >= 1, "cmvn_prior_frames must be at least 1")
        _require(
            0 <= self.context_past <= 20 and 0 <= self.context_ahead <= 10,
            "context frames must be 0-20 past and 0-10 ahead, "
            f"got {self.context_past} and {self.context_ahead}",
        )
        _require(
            VTLN_WARPS[0] <= self.vtln_warp <= VTLN_WARPS[-1],
            f"vtln_warp must be between {VTLN_WARPS[0]} and {VTLN_WARPS[-1]}, got {self.vtln_warp}",
        )
        width = (1 + self.context_past + self.context_ahead) * self.n_mfcc
        _require(
            not self.has_context or 1 <= self.context_dims <= width,
            f"context_dims must be between 1 and {width} (the stacked frames' width), "
            f"got {self.context_dims}",
        )

    @property
    def has_context(self) -> bool:
        """Whether frames are stacked with their neighbours (``core.context``)."""
        return self.context_past > 0 or self.context_ahead > 0

    @property
    def frame_rate(self) -> float:
        """MFCC frames per second (100 for the defaults)."""
        return self.sample_rate / self.hop_length


PAPER_FRONT_END: dict[str, object] = {
    "normalisation": "none",
    "power_floor": 1e-7,
    "context_past": 0,
    "context_ahead": 0,
}
"""The paper's front end as ``FeatureConfig`` settings: absolute MFCCs, the old 1e-7 floor, no
context (``FeatureConfig(**PAPER_FRONT_END)``, for its Fig. 5). It is also what a model file
means by a front-end setting it does not hold: files from before a setting existed were trained
this way."""


@dataclass(frozen=True, kw_only=True)
class EMSettings:
    """What one EM fit of a joint GMM needs (scikit-learn ``GaussianMixture``, full covariances).

    No defaults here: they live in ``TrainConfig``, and ``TrainConfig.em_settings()`` builds these.
    """

    reg_covar: float
    max_iter: int
    tol: float
    subsample: int
    random_state: int


@dataclass(frozen=True)
class TrainConfig:
    """GMM training (EM by scikit-learn ``GaussianMixture``, full covariances).

    ``reg_covar`` is added to the diagonal of every covariance, on standardised features.
    EM sees every ``em_subsample``-th training frame; conversion of training data for the
    principal GMM (paper, "Audio-visual model training") uses all frames. ``random_state``
    seeds EM's k-means++ start, the split into held-out or cross-validation folds, and the
    draws of the ``augment_copies`` multi-condition copies of each training utterance
    (``core.augment``; read by ``data.corpus.read_corpus``). ``feature_scaling`` is how a
    features corpus's channels are scaled before PCA (``core.shape_model.FeatureModel``), and
    ``feature_channels`` which channels its PCA spans (``core.shape_model.mouth_channels``).
    """

    mixtures: int = 32
    aux_mixtures: int = 40
    history: int = 11
    pca_dims: int = 10
    reg_covar: float = 1e-3
    em_subsample: int = 4
    max_iter: int = 100
    tol: float = 1e-3
    random_state: int = 0
    augment_copies: int = 0
    feature_scaling: str = "common"
    feature_channels: str = "auto"
    methods: tuple[str, ...] = METHODS
    histories: tuple[int, ...] = SHIPPED_HISTORIES

    def __post_init__(self) -> None:
        _require(self.mixtures >= 1, f"--mixtures must be at least 1, got {self.mixtures}")
        _require(self.aux_mixtures >= 1, f"--aux-mixtures must be at least 1, got {self.aux_mixtures}")
        _require(self.history >= 1, f"--history (L) must be at least 1, got {self.history}")
        _require(self.pca_dims >= 1, f"--pca-dims must be at least 1, got {self.pca_dims}")
        _require(self.reg_covar > 0, "reg_covar must be positive")
        _require(self.em_subsample >= 1, "em_subsample must be at least 1")
        _require(self.max_iter >= 1, "max_iter must be at least 1")
        _require(self.tol > 0, "tol must be positive")
        _require(self.augment_copies >= 0, f"--augment must be 0 or more, got {self.augment_copies}")
        for m in self.methods:
            _require(m in METHODS, f"unknown method {m!r}; choose from {', '.join(METHODS)}")
        for h in self.histories:
            _require(h >= 1, f"every history L must be at least 1, got {h}")

    def em_settings(self) -> EMSettings:
        """The EM settings of every fit this configuration trains."""
        return EMSettings(
            reg_covar=self.reg_covar,
            max_iter=self.max_iter,
            tol=self.tol,
            subsample=self.em_subsample,
            random_state=self.random_state,
        )


SHAPE_SETS: tuple[str, ...] = ("all", "mouth")
"""Blendshape sets the solver can be limited to (``SolverConfig.shapes``)."""
MOUTH_PREFIXES: tuple[str, ...] = ("jaw", "mouth")
"""Names (ARKit style, any case) of the shapes in the ``"mouth"`` set start with these."""


SOLVERS: tuple[str, ...] = ("paper", "lbfgs", "qp")
"""How eq. 12 is minimised (``SolverConfig.solver``): ``"paper"``, eq. 13-14 solved per frame to
convergence by projected Newton in theta; ``"lbfgs"``, the same per-frame problem by the L-BFGS
the paper names, stopping at a KKT residual of 1e-3; ``"qp"``, the exact box QP, batched."""


@dataclass(frozen=True)
class SolverConfig:
    """Blendshape weights from a landmark shape (eq. 12-14).

    ``beta`` weights the ridge term of eq. 12 and ``max_iter`` is the per-frame iteration budget
    (Newton or L-BFGS), warm-started from the previous frame: a small budget lags behind fast
    mouth movements. ``r`` is the sigmoid slope of eq. 13, kept for the paper's form: both
    per-frame solvers are invariant to rescaling theta, so r changes no weight beyond rounding at
    any budget, and at full convergence every r reaches the box-QP minimiser (docs/solver.md says
    why and what was measured). ``solver`` is one of ``SOLVERS``.
    """

    beta: float = 10.0
    r: float = 0.2
    max_iter: int = 30
    solver: str = "paper"
    shapes: str = "all"
    """Which blendshapes the solve may use: ``"all"``, or ``"mouth"`` (the jaw and mouth shapes;
    the rest stay at 0), for speech whose brows and lids should not follow the voice."""

    def __post_init__(self) -> None:
        _require(
            math.isfinite(self.beta) and self.beta >= 0,
            f"beta must be finite and >= 0, got {self.beta}",
        )
        _require(math.isfinite(self.r) and self.r > 0, f"r must be finite and > 0, got {self.r}")
        _require(self.max_iter >= 1, f"max_iter must be at least 1, got {self.max_iter}")
        _require(self.solver in SOLVERS, f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        _require(
            self.shapes in SHAPE_SETS,
            f"shapes must be one of {', '.join(SHAPE_SETS)}, got {self.shapes!r}",
        )


@dataclass(frozen=True)
class RestGateConfig:
    """The rest gate (``core.rest_gate``): levels in dB of mean log mel power (a full-scale
    1 kHz sine is about -37 dB)."""

    enabled: bool = True
    floor_max_db: float = -52.0
    open_db: float = 3.0
    full_db: float = 12.0
    rise_db_per_s: float = 3.0
    smoothing_s: float = 0.03


@dataclass(frozen=True)
class VADConfig:
    """The energy voice-activity detector that marks silence when a corpus has no alignments
    (``core.vad``): levels in dB of mean log mel power, as for ``RestGateConfig``."""

    speech_db: float = 12.0
    floor_slope_db_per_s: float = 3.0
    min_silence_s: float = 0.25
    min_speech_s: float = 0.05
    hangover_s: float = 0.1

    def __post_init__(self) -> None:
        _require(self.speech_db > 0, f"speech_db must be positive, got {self.speech_db}")
        _require(self.floor_slope_db_per_s > 0, "floor_slope_db_per_s must be positive")
        for name in ("min_silence_s", "min_speech_s", "hangover_s"):
            _require(getattr(self, name) >= 0, f"{name} must be 0 or more, got {getattr(self, name)}")


VTLN_MODES: tuple[str, ...] = ("auto", "off")
"""How an uncalibrated voice's vocal-tract warp is found (``ConvertConfig.vtln``)."""


@dataclass(frozen=True)
class ConvertConfig:
    """What ``lipsync convert`` and the GUI run: method, L, articulation, solver and output rate.

    ``articulation`` (0 to 1) scales the conversion's variance towards the truth's, per PCA
    coefficient (``AudioVisualModel.articulation_gain``): GMM conversion under-opens the mouth,
    and 1 restores the training truth's variance at a small cost in RMSE.

    ``vtln`` is how a voice with no calibration is heard: ``"auto"`` through its own
    vocal-tract-length warp, found from a file's whole speech or, live, as the voice is heard
    (``core.vtln``); ``"off"`` through the model's own filterbank. A calibration fixes the warp.
    """

    method: str = "proposed"
    history: int | None = None
    articulation: float = 0.0
    fps: float = 100.0
    solver: SolverConfig = field(default_factory=SolverConfig)
    rest_gate: RestGateConfig = field(default_factory=RestGateConfig)
    vtln: str = "auto"

    def __post_init__(self) -> None:
        _require(
            self.method in METHODS,
            f"unknown method {self.method!r}; choose from {', '.join(METHODS)}",
        )
        _require(
            self.history is None or self.history >= 1,
            f"history (L) must be at least 1, got {self.history}",
        )
        _require(math.isfinite(self.fps) and self.fps > 0, f"fps must be positive, got {self.fps}")
        _require(
            0.0 <= self.articulation <= 1.0, f"articulation must be between 0 and 1, got {self.articulation}"
        )
        _require(self.vtln in VTLN_MODES, f"vtln must be one of {', '.join(VTLN_MODES)}, got {self.vtln!r}")


@dataclass(frozen=True)
class RenderConfig:
    """Off-screen and on-screen drawing of the head."""

    width: int = 800
    height: int = 600
    samples: int = 4
    fov_degrees: float = 25.0
    background_top: tuple[float, float, float] = (0.30, 0.32, 0.36)
    background_bottom: tuple[float, float, float] = (0.12, 0.13, 0.15)

    def __post_init__(self) -> None:
        _require(16 <= self.width <= 8192 and 16 <= self.height <= 8192, "size must be 16..8192 pixels")
        _require(self.samples in (0, 1, 2, 4, 8, 16), "samples must be 0, 1, 2, 4, 8 or 16")


@dataclass(frozen=True)
class BlenderAddonConfig:
    """The Blender add-on's timing and limits; ``lipsync blender-addon`` writes them into it.

    ``bake_poll_s`` is how often a bake running in the background checks on its ``lipsync
    convert`` child; ``live_poll_s`` how often the live receiver drains its socket (VMC frames
    come 100 a second, a viewport redraws at most about 60 times); ``live_max_datagrams`` caps
    the datagrams one drain reads, so a flood cannot stall Blender's interface; and
    ``live_receive_buffer`` is the socket's receive buffer in bytes (an unbundled VMC frame is 53
    datagrams).
    """

    bake_poll_s: float = 0.1
    live_poll_s: float = 0.008
    live_max_datagrams: int = 4096
    live_receive_buffer: int = 1 << 20

    def __post_init__(self) -> None:
        _require(0.0 < self.bake_poll_s <= 5.0, f"bake_poll_s must be in (0, 5] s, got {self.bake_poll_s}")
        _require(0.0 < self.live_poll_s <= 1.0, f"live_poll_s must be in (0, 1] s, got {self.live_poll_s}")
        _require(self.live_max_datagrams >= 1, "live_max_datagrams must be at least 1")
        _require(self.live_receive_buffer >= 4096, "live_receive_buffer must be at least 4096 bytes")


REDETECT = 5
"""Face tracking runs dlib's face detector every this many frames while it follows a face (every
frame while it has none), and follows the points between (``pipeline.tracking``)."""
TRACK_JOBS = 2
"""Videos tracked at once (``lipsync track``, and ``lipsync train`` on a folder of videos); 0 is
one per core."""
TAKE_FPS = 60.0
"""Frame rate of the weights ``lipsync import-take`` writes from a take (Live Link Face records
about 60 rows a second)."""


SCHEDULERS: tuple[str, ...] = ("none", "local")
"""Where parallel work runs (``pipeline.cluster``): ``none``, joblib's local processes (the
default), or ``local``, a Dask LocalCluster; anything else must be a ``tcp://HOST:PORT`` address."""


def check_scheduler(text: str) -> str:
    """``text`` if it is ``none``, ``local`` or a ``tcp://HOST:PORT`` address.

    Raises
    ------
    ParameterError
        for anything else, before any work.
    """
    if text in SCHEDULERS:
        return text
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "tcp" or not parts.hostname or port is None:
        raise ParameterError(
            f"--scheduler must be none, local or tcp://HOST:PORT (a Dask scheduler), got {text!r}"
        )
    return text


@dataclass(frozen=True)
class CrossvalConfig:
    """Sweep settings. EM sees every ``train.em_subsample``-th frame for at most ``train.max_iter``."""

    mixtures: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64, 128)
    aux_mixtures: tuple[int, ...] = (40, 80)
    folds: int = 5
    train: TrainConfig = field(default_factory=lambda: TrainConfig(em_subsample=8, max_iter=25))
    n_jobs: int = 2
    scheduler: str = SCHEDULERS[0]
    """Where the fits run: ``pipeline.cluster.compute_backend`` (none, local or tcp://HOST:PORT)."""
    features: FeatureConfig = field(default_factory=FeatureConfig)
    """The MFCC front end every fold's model is trained and tested with."""

    def __post_init__(self) -> None:
        if self.folds < 2:
            raise ParameterError(f"--folds must be at least 2, got {self.folds}")
        if not self.mixtures or min(self.mixtures) < 1:
            raise ParameterError("--mixtures needs positive integers, e.g. 1,2,4,8")
        check_scheduler(self.scheduler)
