"""`lipsync evaluate CORPUS [--model MODEL] [--methods ...] [--json]`: each method beside the
training-mean baseline; with `--perturb`, on copies of the held-out utterances whose voice or
channel is changed (``pipeline.robustness``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from lipsync_studio.commands.common import check_methods, name_list, positive_float, progress_bar
from lipsync_studio.config import METHODS

if TYPE_CHECKING:
    from lipsync_studio.core.model import AudioVisualModel


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("evaluate", help="RMSE, mouth error, smoothness and correlation per method")
    p.add_argument("corpus", help="corpus folder of <utt>.wav + <utt>.npz")
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument("--methods", type=name_list, default=METHODS)
    p.add_argument("--history", type=int, default=None, help="L for the proposed method")
    p.add_argument("--held-out", action="store_true", help="only the utterances the model was not trained on")
    p.add_argument("--limit", type=int, default=None, help="only the first N utterances")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--perturb",
        nargs="?",
        const="all",
        default=None,
        metavar="all|NAME,NAME",
        help="evaluate the held-out utterances under changed voices and channels: all, or "
        "condition names such as telephone,quiet_20db (a wrong name lists them); clean always runs",
    )
    p.add_argument(
        "--skip-seconds",
        type=positive_float,
        default=None,
        metavar="S",
        help="with --perturb: also the RMSE over frames after the first S seconds of each utterance",
    )
    p.add_argument("--jobs", type=int, default=1, help="with --perturb: conditions evaluated at once")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.core.evaluation import TRAINING_MEAN, evaluate_model
    from lipsync_studio.core.training import make_segments
    from lipsync_studio.data.corpus import list_utterances, read_corpus
    from lipsync_studio.errors import CorpusError, ParameterError
    from lipsync_studio.io.model_file import load_model
    from lipsync_studio.resources import default_model_path

    methods = check_methods(tuple(args.methods), METHODS)
    model = load_model(args.model or default_model_path())
    names = [w.stem for w, _ in list_utterances(Path(args.corpus))]
    if args.perturb is not None:
        return _run_perturbed(args, model, methods, names)
    if args.held_out:
        held = set(model.meta.get("held_out", []))
        if not held:
            raise ParameterError("this model lists no held-out utterances; train it with --hold-out")
        names = [n for n in names if n in held]
    if args.limit:
        names = names[: args.limit]
    with progress_bar("reading corpus", "utt") as update:
        corpus = read_corpus(args.corpus, names=names, feature_config=model.feature_config, progress=update)
    if corpus.kind != model.kind:
        raise CorpusError(
            f"{args.corpus} is a {corpus.kind} corpus but the model was trained on a {model.kind} corpus"
        )
    segments = make_segments(corpus.utterances, model.visual_model, model.feature_config)
    table = evaluate_model(model, segments, methods, history=args.history)
    result: dict[str, object] = {
        "utterances": len({s.utterance for s in segments}),
        "frames": int(sum(len(s.y) for s in segments)),
        "methods": {m: table[m] for m in methods},
        "baseline": table[TRAINING_MEAN],
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['utterances']} utterances, {result['frames']} frames", file=sys.stderr)
    print(f"{'method':<15}{'rmse':>8}{'mouth %IOD':>12}{'smooth':>9}{'corr':>7}")
    for method, r in table.items():
        mouth = "-" if r["mouth_rmse_iod_pct"] is None else f"{r['mouth_rmse_iod_pct']:.3f}"
        print(f"{method:<15}{r['rmse']:>8.3f}{mouth:>12}{r['smoothness_ratio']:>9.2f}{r['corr']:>7.3f}")
    print(f"({TRAINING_MEAN}: every frame predicted as the training mean; a method must beat its rmse)")
    return 0


def _run_perturbed(
    args: argparse.Namespace, model: AudioVisualModel, methods: tuple[str, ...], names: list[str]
) -> int:
    """`--perturb`: the model's held-out utterances in the corpus (every utterance when it lists
    none), under each condition; a table of RMSE and its ratio to clean, or JSON."""
    from lipsync_studio.core.evaluation import TRAINING_MEAN
    from lipsync_studio.errors import ParameterError
    from lipsync_studio.pipeline.robustness import evaluate_perturbed

    held = set(model.meta.get("held_out", []) or [])
    if held:
        names = [n for n in names if n in held]
        if not names:
            raise ParameterError(f"{args.corpus} holds none of the utterances this model held out")
    else:
        print("this model lists no held-out utterances: evaluating every utterance", file=sys.stderr)
    if args.limit:
        names = names[: args.limit]
    conditions = None if args.perturb == "all" else list(name_list(args.perturb))
    skip = args.skip_seconds or 0.0
    with progress_bar("conditions", "condition") as update:
        result = evaluate_perturbed(
            model, args.corpus, names, conditions, methods=methods, history=args.history,
            skip_seconds=skip, n_jobs=args.jobs, progress=update,
        )  # fmt: skip
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['utterances']} utterances, {result['frames']} frames", file=sys.stderr)
    columns = [("rmse", "rmse"), ("ratio", "/clean")]
    if skip:
        columns.append(("ratio_after_skip", f"/clean>{skip:g}s"))
    width = 9 + sum(max(len(label), 6) + 2 for _, label in columns)
    print(f"{'':<14}" + "".join(f"{m:>{width}}" for m in methods) + f"{TRAINING_MEAN:>15}")
    labels = "".join(f"{label:>{max(len(label), 6) + 2}}" for _, label in columns)
    print(f"{'condition':<14}" + "".join(f"{labels:>{width}}" for _ in methods) + f"{'rmse':>15}")
    for name, row in result["conditions"].items():
        cells = ""
        for m in methods:
            r = row["methods"][m]
            cell = "".join(f"{r[key]:>{max(len(label), 6) + 2}.3f}" for key, label in columns)
            cells += f"{cell:>{width}}"
        print(f"{name:<14}{cells}{row['baseline']['rmse']:>15.3f}")
    ratios = ", ".join(f"{m} {r:.3f}" for m, r in result["baseline_ratio"].items())
    print(f"({TRAINING_MEAN} over each method's clean rmse: {ratios}; a /clean above it is worse than it)")
    return 0
