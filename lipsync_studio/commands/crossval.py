"""`lipsync crossval CORPUS --mixtures 1,2,4,... --folds 5 -o DIR`."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from lipsync_studio.commands.common import add_front_end_options, front_end_config, int_list, progress_bar
from lipsync_studio.config import SCHEDULERS, CrossvalConfig, check_scheduler

DEFAULT = CrossvalConfig()


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    train = DEFAULT.train
    p = subparsers.add_parser("crossval", help="k-fold cross-validation sweeping the number of mixtures")
    p.add_argument("corpus", help="corpus folder of <utt>.wav + <utt>.npz")
    p.add_argument("-o", "--output", required=True, help="folder for fits, crossval.json/.csv/.png")
    p.add_argument("--mixtures", type=int_list, default=DEFAULT.mixtures)
    p.add_argument("--aux-mixtures", type=int_list, default=DEFAULT.aux_mixtures)
    p.add_argument("--folds", type=int, default=DEFAULT.folds)
    p.add_argument("--history", type=int, default=train.history, help="L for the proposed method")
    p.add_argument("--pca-dims", type=int, default=train.pca_dims)
    p.add_argument(
        "--em-subsample", type=int, default=train.em_subsample, help="EM sees every n-th training frame"
    )
    p.add_argument("--max-iter", type=int, default=train.max_iter, help="EM iteration cap")
    p.add_argument("--seed", type=int, default=train.random_state)
    p.add_argument(
        "--jobs",
        type=int,
        default=DEFAULT.n_jobs,
        help="parallel EM fits (local processes or LocalCluster workers)",
    )
    p.add_argument(
        "--scheduler",
        default=DEFAULT.scheduler,
        help="where the fits run: none (joblib's local processes), local (a Dask LocalCluster) or "
        "tcp://HOST:PORT (a running Dask scheduler)",
    )
    p.add_argument("--limit", type=int, default=None, help="use only the first N utterances")
    add_front_end_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.pipeline.cluster import check_reachable

    # Before the corpus is read: an unreachable scheduler costs one line, not minutes of reading.
    if check_scheduler(args.scheduler) not in SCHEDULERS:
        check_reachable(args.scheduler)
    from lipsync_studio.data.corpus import list_utterances, read_corpus
    from lipsync_studio.pipeline.crossval import run_crossval

    train = replace(
        DEFAULT.train,
        history=args.history,
        pca_dims=args.pca_dims,
        em_subsample=args.em_subsample,
        max_iter=args.max_iter,
        random_state=args.seed,
    )
    cfg = CrossvalConfig(
        mixtures=args.mixtures,
        aux_mixtures=args.aux_mixtures,
        folds=args.folds,
        train=train,
        n_jobs=args.jobs,
        scheduler=args.scheduler,
        features=front_end_config(args),
    )
    names = None
    if args.limit:
        from pathlib import Path

        names = [w.stem for w, _ in list_utterances(Path(args.corpus))][: args.limit]
    with progress_bar("reading corpus", "utt") as update:
        corpus = read_corpus(args.corpus, names=names, progress=update, feature_config=cfg.features)
    print(corpus.report.summary(), file=sys.stderr)
    with progress_bar("EM fits", "fit") as update:
        result = run_crossval(corpus, args.output, cfg, progress=update)
    print(json.dumps({k: v for k, v in result.items() if k not in ("fit_seconds",)}, indent=1))
    print(f"wrote {args.output}/crossval.json, crossval.csv, crossval.png", file=sys.stderr)
    return 0
