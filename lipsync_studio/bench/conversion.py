"""Conversion benchmarks, measured side by side in one run and reported as ratios.

- realtime_factor: audio seconds over compute seconds for file -> MFCC -> proposed, on 60 s,
  with BLAS on one thread as conversion runs (``pipeline.one_blas_thread``), and
  realtime_factor_blas_threads: the same with BLAS's own threads, in the same run.
- stream_frame_ms: median cost of one 10 ms frame of streaming MFCC + proposed conversion.
- stream_frame_ms_with_solve: the same plus the paper solver (eq. 13-14) for the frame, and
  stream_frame_ms_with_lbfgs_solve: the same frames with the L-BFGS the paper solver was before,
  the two sessions fed block by block in turn (stream_solve_lbfgs_vs_newton is their ratio).
- <method>_frames_per_s beside sklearn_predict_proba_frames_per_s on the same GMM.
- solver: the blendshape solvers on 30 s of proposed shapes (bench/solver.py): batch box-QP
  and per-frame paper solver rates, the streaming step, the gap to the exact minimiser, and the
  paper solver beside scipy's L-BFGS-B on the same frames.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Mapping
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.bench.solver import LbfgsStream, solver_bench
from lipsync_studio.bench.stopwatch import best_of
from lipsync_studio.config import ConvertConfig
from lipsync_studio.io.audio import load_audio
from lipsync_studio.pipeline.pipeline import Pipeline, one_blas_thread


def long_audio(samples: np.ndarray, seconds: float, rate: int) -> np.ndarray:
    """Repeat a clip to ``seconds`` of audio."""
    n = int(seconds * rate)
    reps = int(np.ceil(n / len(samples)))
    return np.tile(samples, reps)[:n]


def conversion_bench(pipeline: Pipeline, audio_path: str | Path, *, seconds: float = 60.0) -> dict[str, Any]:
    """Figures for the conversion path (see the module docstring)."""
    import soundfile as sf

    model = pipeline.model
    rate = model.feature_config.sample_rate
    clip = load_audio(audio_path, rate).samples
    y = long_audio(clip, seconds, rate)
    out: dict[str, Any] = {"audio_seconds": seconds}
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "bench.wav"
        sf.write(wav, y, rate, subtype="PCM_16")

        def file_to_pca() -> None:
            audio = load_audio(wav, rate)
            model.convert(pipeline.mfcc(audio), "proposed")

        with one_blas_thread():
            out["realtime_factor"] = seconds / best_of(file_to_pca)
        out["realtime_factor_blas_threads"] = seconds / best_of(file_to_pca)
    mfcc = pipeline.extractor(y)
    x = model.source_features(mfcc)
    frames = len(x)
    for method in model.methods:
        out[f"{method}_frames_per_s"] = frames / best_of(partial(model.convert, mfcc, method), 2)
    conventional = model.conventional
    if conventional is not None:
        gm = conventional.to_sklearn()
        xs = x[:, : conventional.dx_]
        out["sklearn_predict_proba_frames_per_s"] = frames / best_of(lambda: gm.predict_proba(xs))
        out["our_posterior_frames_per_s"] = frames / best_of(lambda: conventional.log_posterior(xs))
        out["conventional_vs_sklearn_predict_proba"] = (
            out["conventional_frames_per_s"] / out["sklearn_predict_proba_frames_per_s"]
        )
    out.update(stream_bench(pipeline, y[: 10 * rate]))
    if pipeline.solver is not None:
        # 30 s of the proposed method's shapes: the deltas the solver meets in use.
        shapes = model.visual_model.inverse_transform(model.convert(mfcc[:3000], "proposed"))
        out["solver"] = solver_bench(pipeline.solver, shapes - pipeline.neutral_shape)
    return out


def push_side_by_side(sessions: Mapping[str, Any], y: np.ndarray, hop: int) -> dict[str, list[float]]:
    """Seconds each streaming session (``Pipeline.stream``) takes for each hop of ``y``
    [shape=(n,)], the sessions fed the same hop one after another."""
    timings: dict[str, list[float]] = {key: [] for key in sessions}
    for start in range(0, len(y) - hop, hop):
        block = y[start : start + hop]
        for key, session in sessions.items():
            t0 = time.perf_counter()
            session.push(block)
            timings[key].append(time.perf_counter() - t0)
    return timings


def stream_bench(pipeline: Pipeline, y: np.ndarray) -> dict[str, float]:
    """Median per-frame cost of the streaming path, fed one 10 ms hop at a time."""
    hop = pipeline.model.feature_config.hop_length
    config = ConvertConfig(method="proposed")
    result: dict[str, float] = {}
    plain = pipeline.stream(config)
    times = []
    for start in range(0, len(y) - hop, hop):
        block = y[start : start + hop]
        t0 = time.perf_counter()
        for row in plain.features.push(block):
            plain.converter.step(row)
        times.append(time.perf_counter() - t0)
    # The first frames fill the window; time the steady state.
    result["stream_frame_ms"] = float(np.median(times[5:]) * 1000.0)
    if pipeline.solver is not None:
        sessions = {"stream_frame_ms_with_solve": pipeline.stream(config)}
        before = pipeline.stream(config)
        # The same session with the previous solver in place of the paper solver's stream.
        before._solver = LbfgsStream(pipeline.solver_for(config.solver), config.solver)  # type: ignore[assignment]
        sessions["stream_frame_ms_with_lbfgs_solve"] = before
        timings = push_side_by_side(sessions, y, hop)
        for key, values in timings.items():
            result[key] = float(np.median(values[5:]) * 1000.0)
        result["stream_solve_lbfgs_vs_newton"] = result["stream_frame_ms_with_lbfgs_solve"] / max(
            result["stream_frame_ms_with_solve"], 1e-12
        )
    result["frame_period_ms"] = 1000.0 * hop / pipeline.model.feature_config.sample_rate
    result["stream_frame_fraction_of_period"] = result["stream_frame_ms"] / result["frame_period_ms"]
    return result
