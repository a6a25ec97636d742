"""`lipsync bench --cross-speaker`: the model on the shared clips of GRID s4
(``$LIPSYNC_DATA/grid_s4/utts``), a second speaker, measured by the lip-gap r that does not
depend on the face's shape (``pipeline.evaluate``).

- ``uncalibrated``: every method beside the volume-driven mouth on her clips the model was not
  trained on, heard through each clip's own vocal-tract warp (``--vtln auto``) and unwarped
  (``--vtln off``).
- ``adapted``: the model adapted from video (``lipsync adapt --video``) on her clips outside the
  scored ten (``pipeline.evaluate.hashed_split``), scored on the ten, beside the same model
  uncalibrated on the same ten.
- seconds of each step, and the streaming cost per 10 ms frame (with the solve) with the
  running warp against without it, measured side by side on her speech.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.bench.conversion import push_side_by_side
from lipsync_studio.config import ConvertConfig
from lipsync_studio.data.corpus import list_utterances, read_corpus
from lipsync_studio.io.audio import load_audio
from lipsync_studio.pipeline import Pipeline
from lipsync_studio.pipeline.calibration import calibrate_from_corpus
from lipsync_studio.pipeline.evaluate import evaluate_corpus, hashed_split
from lipsync_studio.resources import shared_data_dir

STREAM_SECONDS = 10.0
"""Seconds of her speech the streaming cost is measured on."""


def _lip_gap(result: dict[str, Any]) -> dict[str, Any]:
    """Pooled lip-gap r of each method and the volume-driven mouth, and who falls below it."""
    rows = {m: row["lip_gap_r"] for m, row in result["methods"].items()}
    rows |= {
        name: row["lip_gap_r"]
        for name, row in result["baselines"].items()
        if row.get("lip_gap_r") is not None
    }
    return {"lip_gap_r": rows, "below_volume": result["below_volume"], "utterances": result["utterances"]}


def _stream_ms(pipeline: Pipeline, samples: np.ndarray) -> dict[str, float]:
    """Median cost of one 10 ms hop with the solve, running warp on and off, side by side."""
    hop = pipeline.model.feature_config.hop_length
    sessions = {
        mode: pipeline.stream(ConvertConfig(method="proposed", vtln=mode)) for mode in ("auto", "off")
    }
    timings = push_side_by_side(sessions, samples, hop)
    out = {
        f"stream_frame_ms_with_solve_vtln_{m}": float(np.median(v[5:]) * 1000.0) for m, v in timings.items()
    }
    out["stream_vtln_auto_vs_off"] = out["stream_frame_ms_with_solve_vtln_auto"] / max(
        out["stream_frame_ms_with_solve_vtln_off"], 1e-12
    )
    out["stream_vtln_max_frame_ms"] = float(np.max(timings["auto"][5:]) * 1000.0)
    return out


def cross_speaker_bench(pipeline: Pipeline, corpus: str | Path | None = None) -> dict[str, Any]:
    """The figures of the module docstring, under ``cross_speaker``.

    Parameters
    ----------
    pipeline : the loaded model (and head, unused); the model's listed training utterances of
        this corpus are never scored
    corpus : a tracked corpus of one speaker the model's own speaker is not (default: the
        shared GRID s4 clips)
    """
    from lipsync_studio.errors import CorpusError

    root = Path(corpus) if corpus else shared_data_dir() / "grid_s4" / "utts"
    if not root.is_dir():
        raise CorpusError(
            f"{root}: no such corpus folder; --cross-speaker reads GRID s4 from $LIPSYNC_DATA/grid_s4/utts "
            "(set LIPSYNC_DATA to the shared data folder) or the tracked corpus given after it"
        )
    model = pipeline.model
    names = [wav.stem for wav, _ in list_utterances(root)]
    trained = {n for entry in model.meta.get("speakers", []) for n in entry.get("train_utterances", [])}
    unseen = [n for n in names if n not in trained]
    scored, pool = hashed_split(names)
    scored = [n for n in scored if n not in trained]
    out: dict[str, Any] = {"corpus": str(root), "clips": len(names), "unseen_clips": len(unseen)}
    start = time.perf_counter()
    for mode in ("auto", "off"):
        result = evaluate_corpus(model, root, model.methods, names=unseen, vtln=mode)
        out[f"uncalibrated_vtln_{mode}"] = _lip_gap(result)
        if mode == "auto" and result["vtln_warps"]:
            out["vtln_median_warp"] = float(np.median(result["vtln_warps"]))
    out["uncalibrated_seconds"] = round(time.perf_counter() - start, 2)
    if scored and pool:
        start = time.perf_counter()
        adapting = read_corpus(root, names=pool, feature_config=model.feature_config)
        adapted = calibrate_from_corpus(model, adapting)
        out["adapt_seconds"] = round(time.perf_counter() - start, 2)
        out["adapt_speech_seconds"] = round(float(adapted.meta["voice"]["seconds"]), 1)
        before = evaluate_corpus(model, root, model.methods, names=scored)
        after = evaluate_corpus(adapted, root, model.methods, names=scored)
        out["adapted"] = {"clips_adapted_on": len(pool), "before": _lip_gap(before), "after": _lip_gap(after)}
    samples = np.concatenate(
        [load_audio(wav, model.feature_config.sample_rate).samples for wav, _ in list_utterances(root)[:6]]
    )
    out.update(_stream_ms(pipeline, samples[: int(STREAM_SECONDS * model.feature_config.sample_rate)]))
    return {"cross_speaker": out}
