"""`lipsync bench --robustness`: the perturbed held-out benchmark (``pipeline.robustness``) on a
model's own training corpus, every condition and method."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.pipeline.robustness import evaluate_perturbed, held_out_names

BENCH_UTTERANCES = 40
BENCH_SKIP_SECONDS = 1.0
"""The full benchmark: the first 40 held-out utterances, and the RMSE after the first second too."""


def robustness_bench(
    model: AudioVisualModel,
    *,
    corpus: str | Path | None = None,
    limit: int = BENCH_UTTERANCES,
    skip_seconds: float = BENCH_SKIP_SECONDS,
    n_jobs: int = 1,
) -> dict[str, Any]:
    """The full benchmark: every condition and method of the model on its first ``limit``
    held-out utterances, from its own training corpus unless ``corpus`` is given.

    Returns
    -------
    dict with ``robustness`` (``evaluate_perturbed``'s result) and ``robustness_seconds``
    (the whole run, reading included)
    """
    from lipsync_studio.data.model_corpus import corpus_root

    start = time.perf_counter()
    root = Path(corpus) if corpus is not None else corpus_root(model)
    result = evaluate_perturbed(
        model,
        root,
        held_out_names(model, limit=limit),
        methods=model.methods,
        skip_seconds=skip_seconds,
        n_jobs=n_jobs,
    )
    return {"robustness": result, "robustness_seconds": round(time.perf_counter() - start, 2)}
