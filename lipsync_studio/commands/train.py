"""`lipsync train CORPUS -o MODEL [--mixtures M] [--aux-mixtures MA] [--history L] ...`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lipsync_studio.commands.common import (
    add_front_end_options,
    front_end_config,
    int_list,
    name_list,
    progress_bar,
)
from lipsync_studio.config import METHODS, SHIPPED_HISTORIES, TrainConfig


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = TrainConfig()
    p = subparsers.add_parser("train", help="train the GMMs of every method on a corpus")
    p.add_argument(
        "corpus",
        help="corpus folder of <utt>.wav + <utt>.npz (landmarks or features), or a folder of videos "
        "(tracked first, see `lipsync track`)",
    )
    p.add_argument(
        "--tracked",
        type=Path,
        default=None,
        help="where a folder of videos is tracked to (default: the user cache)",
    )
    p.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    p.add_argument(
        "--mixtures",
        type=int,
        default=d.mixtures,
        help="M, mixtures of the conventional, principal and trajectory GMMs",
    )
    p.add_argument(
        "--aux-mixtures", type=int, default=d.aux_mixtures, help="Ma, mixtures of the auxiliary GMM"
    )
    p.add_argument(
        "--history",
        type=int,
        default=d.history,
        help="L, the default history of the proposed method",
    )
    p.add_argument(
        "--histories",
        type=int_list,
        default=SHIPPED_HISTORIES,
        help="every L to train a principal GMM for",
    )
    p.add_argument("--pca-dims", type=int, default=d.pca_dims)
    p.add_argument(
        "--methods",
        type=name_list,
        default=METHODS,
        help="comma-separated subset of " + ",".join(METHODS),
    )
    p.add_argument(
        "--seed", type=int, default=d.random_state, help="random state of EM and of the hold-out split"
    )
    p.add_argument(
        "--augment",
        type=int,
        default=d.augment_copies,
        metavar="K",
        help="K multi-condition copies of each training utterance (random voice, room, band, noise, level)",
    )
    add_front_end_options(p)
    p.add_argument("--em-subsample", type=int, default=d.em_subsample, help="EM sees every n-th frame")
    p.add_argument("--max-iter", type=int, default=d.max_iter, help="EM iteration cap")
    p.add_argument(
        "--hold-out",
        type=float,
        default=0.0,
        help="fraction of utterances kept out of training (listed in the model)",
    )
    p.add_argument("--jobs", type=int, default=2, help="parallel EM fits")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from lipsync_studio.commands.track import corpus_from_videos
    from lipsync_studio.core.training import train_model
    from lipsync_studio.data.corpus import list_utterances, read_corpus
    from lipsync_studio.errors import ParameterError
    from lipsync_studio.io.model_file import save_model
    from lipsync_studio.pipeline.crossval import fold_names

    cfg = TrainConfig(
        mixtures=args.mixtures,
        aux_mixtures=args.aux_mixtures,
        history=args.history,
        pca_dims=args.pca_dims,
        em_subsample=args.em_subsample,
        max_iter=args.max_iter,
        random_state=args.seed,
        augment_copies=args.augment,
        methods=tuple(args.methods),
        histories=tuple(args.histories),
    )
    features = front_end_config(args)
    if not 0.0 <= args.hold_out < 1.0:
        raise ParameterError(f"--hold-out must be in [0, 1), got {args.hold_out}")
    corpus_dir = corpus_from_videos(Path(args.corpus), cache=args.tracked, jobs=args.jobs)
    names = [w.stem for w, _ in list_utterances(corpus_dir)]
    held_out: list[str] = []
    if args.hold_out > 0:
        k = int(round(1.0 / args.hold_out))
        held_out = sorted(fold_names(names, k, cfg.random_state)[0])
        names = [n for n in names if n not in set(held_out)]
    with progress_bar("reading corpus", "utt") as update:
        corpus = read_corpus(
            corpus_dir,
            names=names,
            progress=update,
            augment_copies=cfg.augment_copies,
            random_state=cfg.random_state,
            feature_config=features,
        )
    print(corpus.report.summary(), file=sys.stderr)
    with progress_bar("EM fits", "fit") as update:
        model = train_model(
            corpus.utterances,
            corpus.kind,
            train_config=cfg,
            feature_config=features,
            feature_names=corpus.feature_names,
            n_jobs=args.jobs,
            progress=lambda stage, done, total: update(done, total, stage),
            corpus_name=Path(args.corpus).resolve().name,
            held_out=held_out,
        )
    model.meta["report"] = corpus.report.summary()
    path = save_model(model, args.output)
    fits = model.meta["fits"]
    print(
        f"wrote {path}: {model.kind} model, methods {', '.join(model.methods)}, "
        f"L in {list(model.histories)}, {model.meta['frames']} frames "
        f"({int(np.sum([f['seconds'] for f in fits.values()]))} s of EM)"
    )
    return 0
