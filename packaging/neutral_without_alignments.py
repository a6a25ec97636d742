"""The speaker's neutral without word alignments, against the one found with them.

Reads a model's training utterances twice, with their ``.align`` silence marks and with the
marks ignored (silence from the energy detector, ``core.vad``), and takes the neutral from each
through the model's own shape model (``core.training.neutral_from_silence``). The neutral only
enters conversion through the rest gate, so the held-out RMSE compared is the app's output: the
conversion gated towards each neutral (``Pipeline.gate_towards_neutral``, default gate).

    python packaging/neutral_without_alignments.py [--model MODEL] [--corpus CORPUS] [--limit N]

Prints JSON: the mouth (points 48-67) and whole-shape RMS distance in pixels between the two
neutrals, how the silence marks agree, and per method the held-out RMSE (eq. 15) with each.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

from lipsync_studio.config import RestGateConfig
from lipsync_studio.core.evaluation import mouth_rmse_iod_pct, rmse
from lipsync_studio.core.training import make_segments, neutral_from_silence
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.data.model_corpus import corpus_root, training_names
from lipsync_studio.io.model_file import load_model
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.resources import default_model_path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default=None, help="a landmarks model (default: the bundled one)")
    p.add_argument("--corpus", default=None, help="its corpus folder (default: found from the model)")
    p.add_argument("--limit", type=int, default=None, help="only the first N training utterances")
    args = p.parse_args(argv)

    model = load_model(args.model or default_model_path())
    root = Path(args.corpus) if args.corpus else corpus_root(model)
    names = training_names(model, root)[: args.limit]
    fc = model.feature_config
    marks = {}
    neutrals = {}
    for label, aligned in (("alignments", True), ("energy detector", False)):
        corpus = read_corpus(root, names=names, feature_config=fc, alignments=aligned)
        marks[label] = np.concatenate([u.silent for u in corpus.utterances])
        neutrals[label] = neutral_from_silence(
            make_segments(corpus.utterances, model.visual_model, fc), model.visual_model
        )
    a, b = neutrals["alignments"], neutrals["energy detector"]
    mouth = np.r_[48:68]
    by_align, by_vad = marks["alignments"], marks["energy detector"]
    result: dict[str, object] = {
        "model": str(args.model or default_model_path()),
        "training_utterances": len(names),
        "neutral_mouth_rms_px": float(np.sqrt(np.mean(np.sum((a[mouth] - b[mouth]) ** 2, axis=1)))),
        "neutral_rms_px": float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))),
        "silence_share": {"alignments": float(by_align.mean()), "energy detector": float(by_vad.mean())},
        "frames_agreeing": float(np.mean(by_align == by_vad)),
        "detected_silence_that_is_sil": float(by_align[by_vad].mean()),
    }
    held = [str(n) for n in model.meta.get("held_out", [])]
    if held:
        test = read_corpus(root, names=held, feature_config=fc)
        segments = make_segments(test.utterances, model.visual_model, fc)
        pipeline = Pipeline(model)
        gate = pipeline.rest_gate(RestGateConfig())
        methods = {}
        for method in ("proposed", "conventional"):
            if method not in model.methods:
                continue
            raw = [model.convert(s.x, method) for s in segments]
            gates = [gate(s.x[:, 0]) for s in segments]
            row = {}
            for label, neutral in (("alignments", a), ("energy detector", b)):
                with_neutral = copy.copy(model)
                with_neutral.neutral = neutral
                coeffs = with_neutral.neutral_coefficients
                gated = [coeffs + g[:, None] * (y - coeffs) for y, g in zip(raw, gates, strict=True)]
                row[label] = {
                    "rmse": rmse(np.vstack(gated), np.vstack([s.y for s in segments])),
                    "mouth_rmse_iod_pct": mouth_rmse_iod_pct(
                        model.visual_model.inverse_transform(np.vstack(gated)),
                        np.vstack([s.shapes for s in segments if s.shapes is not None]),
                    ),
                }
            row["rmse_ratio"] = row["energy detector"]["rmse"] / row["alignments"]["rmse"]
            methods[method] = row
        result["held_out"] = len(held)
        result["gated_held_out"] = methods
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
