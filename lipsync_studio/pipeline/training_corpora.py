"""Several speakers' corpora read for one model (``lipsync train CORPUS [CORPUS ...]``).

Each corpus is one speaker. The first is the model's own: its face and neutral are the model's,
and its voice is the reference. Each later speaker can be heard through the vocal-tract warp
that brings their voice nearest the first speaker's (speaker-adaptive training with VTLN): a
quick GMM on the first speaker's frames scores every warp of ``config.VTLN_WARPS`` on the later
speaker's speech (``core.adapt.choose_warp``), and the corpus is read through the best. The
visual side needs nothing here: training takes each speaker's motion about their own face
(``core.shape_model.ShapeModel``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.config import FeatureConfig, TrainConfig
from lipsync_studio.core.adapt import choose_warp
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.training import prepare
from lipsync_studio.data.corpus import Corpus, Utterance, list_utterances, read_corpus
from lipsync_studio.errors import CorpusError
from lipsync_studio.io.audio import load_audio

logger = logging.getLogger(__name__)

REFERENCE_EM_SUBSAMPLE = 16
"""EM of the quick reference GMM that warps are scored under sees every 16th frame."""
REFERENCE_MAX_ITER = 25


@dataclass
class SpeakerCorpus:
    """One speaker's corpus to train on: its name, folder and multi-condition copies."""

    name: str
    root: Path
    copies: int = 0
    warp: float = 1.0
    report: str = ""
    train: list[str] = field(default_factory=list)
    held_out: list[str] = field(default_factory=list)

    @property
    def corpus_name(self) -> str:
        """What the model records as the corpus (``data.model_corpus.corpus_root`` finds it)."""
        return self.root.resolve().name


@dataclass
class TrainingCorpora:
    """The utterances of every speaker, in order, ready for ``core.training.train_model``."""

    speakers: list[SpeakerCorpus]
    utterances: list[Utterance]
    kind: str
    feature_names: tuple[str, ...]

    @property
    def held_out(self) -> list[str]:
        """The model's own speaker's held-out utterances (``meta["held_out"]``, where RMSE of
        eq. 15 means something); every speaker's are in ``meta["speakers"]`` (``record``)."""
        return sorted(self.speakers[0].held_out)

    def record(self, model: AudioVisualModel) -> None:
        """Write into ``model.meta`` where each speaker came from and how it was read."""
        by_name = {s.name: s for s in self.speakers}
        entries: list[dict[str, Any]] = []
        for entry in model.meta.get("speakers", []):
            speaker = by_name.get(entry["name"])
            if speaker is not None:
                entry = dict(
                    entry,
                    corpus=speaker.corpus_name,
                    warp=speaker.warp,
                    copies=speaker.copies,
                    train_utterances=sorted(speaker.train),
                    held_out=sorted(speaker.held_out),
                )
            entries.append(entry)
        model.meta["speakers"] = entries
        model.meta["report"] = "; ".join(f"{s.name}: {s.report}" for s in self.speakers)


def _hold_out(names: list[str], hold_out: float, random_state: int) -> tuple[list[str], list[str]]:
    from lipsync_studio.pipeline.crossval import fold_names

    if hold_out <= 0:
        return names, []
    held = set(fold_names(names, int(round(1.0 / hold_out)), random_state)[0])
    return [n for n in names if n not in held], sorted(held)


def _read(
    speaker: SpeakerCorpus, feature_config: FeatureConfig, random_state: int, copies: int, progress: Any
) -> Corpus:
    return read_corpus(
        speaker.root,
        names=speaker.train,
        feature_config=replace(feature_config, vtln_warp=speaker.warp),
        augment_copies=copies,
        random_state=random_state,
        speaker=speaker.name,
        progress=progress,
    )


def reference_model(
    utterances: Sequence[Utterance],
    kind: str,
    train_config: TrainConfig,
    feature_config: FeatureConfig,
    feature_names: tuple[str, ...],
) -> AudioVisualModel:
    """A quick model of the first speaker's recorded utterances: its front end and standardisation,
    and one GMM of ``aux_mixtures`` (EM on every ``REFERENCE_EM_SUBSAMPLE``-th frame) that warps
    are scored under."""
    recorded = [u for u in utterances if not u.condition]
    model, _, data = prepare(recorded, kind, train_config, feature_config, feature_names)
    em = replace(train_config.em_settings(), subsample=REFERENCE_EM_SUBSAMPLE, max_iter=REFERENCE_MAX_ITER)
    model.conventional = JointGMM(train_config.aux_mixtures, em=em).fit(np.vstack(data.x), np.vstack(data.y))
    return model


def speaker_warp(model: AudioVisualModel, speaker: SpeakerCorpus) -> float:
    """The warp of ``config.VTLN_WARPS`` under which ``speaker``'s recordings are most likely."""
    from lipsync_studio.pipeline.calibration import warped_mfccs

    rate = model.feature_config.sample_rate
    signals = [load_audio(speaker.root / f"{n}.wav", rate).samples for n in speaker.train]
    return choose_warp(model, warped_mfccs(model, signals))


def read_speakers(
    speakers: Sequence[SpeakerCorpus],
    *,
    feature_config: FeatureConfig,
    train_config: TrainConfig,
    hold_out: float = 0.0,
    keep_out: Collection[str] = (),
    warps: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> TrainingCorpora:
    """Read every speaker's corpus, holding out ``hold_out`` of the first speaker's (the model's
    own, whose held-out RMSE of eq. 15 means something) and the utterances named in ``keep_out``
    (of any speaker), and (``warps``) each later speaker through their vocal-tract warp.

    Raises
    ------
    CorpusError
        when two speakers have one name, or the corpora are of different kinds.
    """
    names = [s.name for s in speakers]
    if len(set(names)) != len(names):
        raise CorpusError(
            f"two corpora are both named {next(n for n in names if names.count(n) > 1)!r}; "
            "give each speaker's corpus a folder of its own name"
        )
    total = sum(len(list_utterances(s.root)) for s in speakers)
    done = 0

    def step(i: int, _: int) -> None:
        if progress:
            progress(done + i, total)

    corpora: list[Corpus] = []
    reference: AudioVisualModel | None = None
    for k, speaker in enumerate(speakers):
        all_names = [w.stem for w, _ in list_utterances(speaker.root)]
        share = hold_out if k == 0 else 0.0
        train, held = _hold_out(all_names, share, train_config.random_state)
        speaker.train = [n for n in train if n not in keep_out]
        speaker.held_out = sorted(set(held) | (set(all_names) & set(keep_out)))
        if not speaker.train:
            raise CorpusError(f"{speaker.root}: every utterance is kept out; nothing is left to train on")
        if k > 0 and warps:
            if reference is None:
                first = corpora[0]
                reference = reference_model(
                    first.utterances, first.kind, train_config, feature_config, first.feature_names
                )
            speaker.warp = speaker_warp(reference, speaker)
            logger.info("speaker %s: vocal-tract warp %.2f", speaker.name, speaker.warp)
        corpus = _read(speaker, feature_config, train_config.random_state, speaker.copies, step)
        if corpora and (corpus.kind != corpora[0].kind or corpus.feature_names != corpora[0].feature_names):
            raise CorpusError(
                f"{speaker.root} is a {corpus.kind} corpus unlike {speakers[0].root}: "
                "every speaker's corpus must hold the same kind of visual track"
            )
        speaker.report = corpus.report.summary()
        corpora.append(corpus)
        done += len(all_names)
    return TrainingCorpora(
        speakers=list(speakers),
        utterances=[u for c in corpora for u in c.utterances],
        kind=corpora[0].kind,
        feature_names=corpora[0].feature_names,
    )
