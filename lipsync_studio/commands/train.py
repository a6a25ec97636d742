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
    p = subparsers.add_parser("train", help="train the GMMs of every method on one or more speakers' corpora")
    p.add_argument(
        "corpus",
        nargs="+",
        help="corpus folders of <utt>.wav + <utt>.npz (landmarks or features), or folders of videos "
        "(tracked first, see `lipsync track`), one speaker each; the first is the model's own speaker, "
        "whose face and neutral it draws",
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
        help="fraction of the first corpus's utterances kept out of training (listed in the model)",
    )
    p.add_argument(
        "--speaker-copies",
        type=int,
        default=None,
        metavar="K",
        help="multi-condition copies of each utterance of the speakers after the first (default: as "
        "--augment); more copies give a short corpus more weight",
    )
    p.add_argument(
        "--speaker-warps",
        choices=("auto", "none"),
        default="auto",
        help="auto: each speaker after the first is heard through the vocal-tract warp that brings "
        "their voice nearest the first speaker's (chosen by likelihood); none: no warps",
    )
    p.add_argument("--jobs", type=int, default=2, help="parallel EM fits")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from lipsync_studio.commands.track import corpus_from_videos
    from lipsync_studio.core.training import train_model
    from lipsync_studio.data.corpus import corpus_speaker
    from lipsync_studio.errors import ParameterError
    from lipsync_studio.io.model_file import save_model
    from lipsync_studio.pipeline.training_corpora import SpeakerCorpus, read_speakers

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
    if args.speaker_copies is not None and args.speaker_copies < 0:
        raise ParameterError(f"--speaker-copies must be 0 or more, got {args.speaker_copies}")
    if args.tracked is not None and len(args.corpus) > 1:
        raise ParameterError("--tracked takes one folder of videos; track several with `lipsync track` first")
    speakers = []
    for i, given in enumerate(args.corpus):
        path = Path(given)
        folder = corpus_from_videos(path, cache=args.tracked, jobs=args.jobs)
        copies = cfg.augment_copies if i == 0 or args.speaker_copies is None else args.speaker_copies
        speakers.append(SpeakerCorpus(name=corpus_speaker(path), root=folder, copies=copies))
    with progress_bar("reading corpus", "utt") as update:
        corpora = read_speakers(
            speakers,
            feature_config=features,
            train_config=cfg,
            hold_out=args.hold_out,
            warps=args.speaker_warps == "auto",
            progress=update,
        )
    for speaker in corpora.speakers:
        warp = f", vocal-tract warp {speaker.warp:.2f}" if len(corpora.speakers) > 1 else ""
        print(f"{speaker.name}: {speaker.report}{warp}", file=sys.stderr)
    with progress_bar("EM fits", "fit") as update:
        model = train_model(
            corpora.utterances,
            corpora.kind,
            train_config=cfg,
            feature_config=features,
            feature_names=corpora.feature_names,
            n_jobs=args.jobs,
            progress=lambda stage, done, total: update(done, total, stage),
            corpus_name=corpora.speakers[0].corpus_name,
            held_out=corpora.held_out,
        )
    corpora.record(model)
    path = save_model(model, args.output)
    fits = model.meta["fits"]
    print(
        f"wrote {path}: {model.kind} model of {len(corpora.speakers)} speaker(s), methods "
        f"{', '.join(model.methods)}, L in {list(model.histories)}, {model.meta['frames']} frames "
        f"({int(np.sum([f['seconds'] for f in fits.values()]))} s of EM)"
    )
    return 0
