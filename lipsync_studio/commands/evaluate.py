"""`lipsync evaluate CORPUS [--model MODEL] [--methods ...] [--json]`: each method beside the
volume-driven mouth and the training mean, on any speaker's corpus (``pipeline.evaluate``); with
`--perturb`, on copies of the held-out utterances whose voice or channel is changed
(``pipeline.robustness``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lipsync_studio.commands.common import (
    add_vtln_option,
    check_methods,
    name_list,
    positive_float,
    progress_bar,
)
from lipsync_studio.config import METHODS

if TYPE_CHECKING:
    from lipsync_studio.core.model import AudioVisualModel


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="lip-gap r and motion error on any speaker; RMSE, smoothness and correlation on the model's own",
    )
    p.add_argument("corpus", help="corpus folder of <utt>.wav + <utt>.npz")
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument(
        "--voice", default=None, metavar="VOICE.npz", help="a calibration of the model (`lipsync adapt`)"
    )
    p.add_argument("--methods", type=name_list, default=METHODS)
    p.add_argument("--history", type=int, default=None, help="L for the proposed method")
    p.add_argument("--held-out", action="store_true", help="only the utterances the model was not trained on")
    p.add_argument("--limit", type=int, default=None, help="only the first N utterances")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--per-utterance", action="store_true", help="also the lip-gap r of every utterance")
    add_vtln_option(p)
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
    from lipsync_studio.data.corpus import list_utterances
    from lipsync_studio.errors import ParameterError
    from lipsync_studio.io.model_file import load_model
    from lipsync_studio.pipeline.evaluate import evaluate_corpus
    from lipsync_studio.resources import default_model_path

    methods = check_methods(tuple(args.methods), METHODS)
    model = load_model(args.model or default_model_path())
    if args.voice:
        from lipsync_studio.io.voice_file import load_voice

        model = load_voice(args.voice, model)
    names = [w.stem for w, _ in list_utterances(Path(args.corpus))]
    if args.perturb is not None:
        return _run_perturbed(args, model, methods, names)
    if args.held_out:
        held = set(model.meta.get("held_out", []))
        if not held:
            raise ParameterError("this model lists no held-out utterances; train it with --hold-out")
        names = [n for n in names if n in held]
        if not names:
            raise ParameterError(f"{args.corpus} holds none of the utterances this model held out")
    if args.limit:
        names = names[: args.limit]
    with progress_bar("reading corpus", "utt") as update:
        result = evaluate_corpus(
            model, args.corpus, methods, names=names, history=args.history, vtln=args.vtln, progress=update
        )
    if args.json:
        print(json.dumps(result))
        return 0
    print_result(result, per_utterance=args.per_utterance)
    return 0


def _cell(value: float | None, width: int, digits: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.{digits}f}"


def print_result(result: dict[str, Any], *, per_utterance: bool = False) -> None:
    """The table of ``pipeline.evaluate.evaluate_corpus``'s result, and what it says."""
    import numpy as np

    from lipsync_studio.core.evaluation import TRAINING_MEAN, VOLUME_MOUTH

    own = result["own_speaker"]
    rows = {**result["methods"], **result["baselines"]}
    print(f"{result['utterances']} utterances, {result['frames']} frames", file=sys.stderr)
    if result["vtln_warps"]:
        warps = np.array(result["vtln_warps"])
        print(
            f"each heard through its own vocal-tract warp: median {np.median(warps):.2f} "
            f"({warps.min():.2f} to {warps.max():.2f}); --vtln off hears them unwarped",
            file=sys.stderr,
        )
    if result["face_distance_iod_pct"] is not None:
        whose = "the model's own speaker" if own else "not a speaker the model knows"
        print(
            f"the corpus's mean face is {result['face_distance_iod_pct']:.2f} % of the inter-ocular "
            f"distance from the nearest face the model knows: {whose}",
            file=sys.stderr,
        )
    shapes = any(r["lip_gap_r"] is not None for r in rows.values())
    header = f"{'':<21}"
    if shapes:
        header += f"{'lip-gap r':>10}{'median r':>10}{'motion %IOD':>13}"
    if own:
        header += f"{'rmse':>8}{'mouth %IOD':>12}{'smooth':>9}{'corr':>7}"
    print(header)
    for name, r in rows.items():
        line = f"{name:<21}"
        if shapes:
            line += _cell(r["lip_gap_r"], 10, 3) + _cell(r["lip_gap_r_median"], 10, 3)
            line += _cell(r["motion_error_iod_pct"], 13, 2)
        if own:
            line += _cell(r["rmse"], 8, 3) + _cell(r["mouth_rmse_iod_pct"], 12, 3)
            line += _cell(None if name == VOLUME_MOUTH else r["smoothness_ratio"], 9, 2)
            line += _cell(r["corr"], 7, 3)
        print(line)
    if per_utterance and shapes:
        names = [n for n in rows if any(u.get(n) is not None for u in result["per_utterance"])]
        print("\nlip-gap r per utterance")
        print(f"{'utterance':<21}" + "".join(f"{n[:12]:>13}" for n in names))
        for u in result["per_utterance"]:
            print(f"{u['utterance']:<21}" + "".join(_cell(u.get(n), 13, 3) for n in names))
    if own:
        print(f"({TRAINING_MEAN}: every frame predicted as the training mean; a method must beat its rmse)")
    else:
        print(
            "(RMSE of the PCA coefficients compares faces, not motion, on a speaker the model does not "
            "know: only the measures that do not depend on the face's shape are shown)"
        )
    if VOLUME_MOUTH in rows and rows[VOLUME_MOUTH]["lip_gap_r"] is not None:
        floor = rows[VOLUME_MOUTH]["lip_gap_r"]
        below = result["below_volume"]
        if below:
            for m in below:
                r = result["methods"][m]["lip_gap_r"]
                value = "no lip-gap r" if r is None else f"lip-gap r {r:.3f}"
                print(f"{m} does NOT beat the volume-driven mouth here ({value} against {floor:.3f})")
        else:
            margin = min(result["methods"][m]["lip_gap_r"] for m in result["methods"]) - floor
            print(f"every method beats the volume-driven mouth ({floor:.3f}) by {margin:.3f} or more")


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
            skip_seconds=skip, vtln=args.vtln, n_jobs=args.jobs, progress=update,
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
