"""Where a model's training corpus is, and its training segments read again.

A model records the name of the corpus it was trained on, the utterances it was trained on
and those it held out (``core.training.train_model``). Training a new L for it
(``pipeline.retrain``) needs those same utterances again, read with the model's own MFCC
settings and put through its own shape model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.training import Segment, make_segments
from lipsync_studio.errors import CorpusError


def corpus_root(model: AudioVisualModel, speaker: dict[str, Any] | None = None) -> Path:
    """The folder of the model's training corpus, found from ``model.meta["corpus"]`` (or of one
    of its speakers, from that speaker's ``corpus`` and ``train_utterances``).

    Looked for as an absolute path, ``$LIPSYNC_DATA/<corpus>`` or ``$LIPSYNC_DATA/*/<corpus>``
    (the bundled model records ``"utts"``, found as ``$LIPSYNC_DATA/grid_s1/utts``); the first
    folder holding the ``.npz`` tracks of every utterance the model lists (``train_utterances``,
    else ``held_out``) wins, so another speaker's ``utts`` is never taken for it.

    Raises
    ------
    CorpusError
        when the model does not name its corpus or the folder cannot be found.
    """
    from lipsync_studio.resources import shared_data_dir

    source = speaker if speaker is not None else model.meta
    name = str(source.get("corpus", "") or "")
    data = shared_data_dir()
    if not name:
        raise CorpusError(
            "this model does not record its training corpus, so no new L can be trained for it; "
            "pick a shipped L, or retrain the model with `lipsync train CORPUS ... --histories L`"
        )
    candidates = [Path(name), data / name, *sorted(data.glob(f"*/{name}"))]
    # A bare folder name such as "utts" can match several corpora (one per speaker); only a
    # folder holding the utterances the model lists (trained on or held out) is its corpus.
    listed = [str(n) for n in (source.get("train_utterances") or source.get("held_out") or [])]
    rejected = []
    for path in candidates:
        if not (path.is_absolute() and path.is_dir() and any(path.glob("*.npz"))):
            continue
        if all((path / f"{n}.npz").is_file() for n in listed):
            return path
        rejected.append(str(path))
    if rejected:
        raise CorpusError(
            f"no folder named {name!r} under {data} holds this model's utterances (looked in "
            f"{', '.join(rejected)}); set LIPSYNC_DATA to the data folder it was trained from, or "
            "pick a shipped L"
        )
    raise CorpusError(
        f"the model's training corpus {name!r} was not found under {data}; set LIPSYNC_DATA to the "
        "folder holding it, or pick a shipped L"
    )


def training_names(model: AudioVisualModel, root: Path) -> list[str]:
    """The utterances the model was trained on: listed in the model, or the corpus minus held-out."""
    listed = model.meta.get("train_utterances")
    if listed:
        return [str(n) for n in listed]
    held_out = set(model.meta.get("held_out", []) or [])
    return sorted(p.stem for p in root.glob("*.wav") if p.stem not in held_out)


def training_segments(
    model: AudioVisualModel,
    *,
    root: Path | None = None,
    names: list[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[Segment]:
    """The model's training utterances as segments through its own shape model, with the
    multi-condition copies it was trained with (the same draws: see ``read_corpus``).

    Parameters
    ----------
    root : corpus folder (default: ``corpus_root(model)``)
    names : utterances (default: ``training_names(model, root)``)
    progress : progress(done, total) while reading; it may raise to stop

    Raises
    ------
    CorpusError
        when the corpus is not found, holds nothing to train on, or is of another kind.
    """
    from lipsync_studio.data.corpus import read_corpus

    speakers = [sp for sp in model.meta.get("speakers", []) if "train_utterances" in sp]
    if len(speakers) > 1 and root is None and names is None:
        return _speakers_segments(model, speakers, progress)
    root = root if root is not None else corpus_root(model)
    names = names if names is not None else training_names(model, root)
    if not names:
        raise CorpusError(f"{root}: no training utterances left to train on")
    corpus = read_corpus(
        root,
        feature_config=model.feature_config,
        names=names,
        progress=progress,
        augment_copies=int(model.meta.get("augment_copies", 0)),
        random_state=int(model.meta.get("random_state", model.meta.get("seed", 0))),
    )
    if corpus.kind != model.kind:
        raise CorpusError(f"{root}: a {corpus.kind} corpus cannot train this {model.kind} model")
    return make_segments(corpus.utterances, model.visual_model, model.feature_config)


def _speakers_segments(
    model: AudioVisualModel, speakers: list[dict[str, Any]], progress: Callable[[int, int], None] | None
) -> list[Segment]:
    """``training_segments`` of a model of several speakers: each speaker's corpus read as it was
    trained (its warp and copies) and taken about that speaker's face."""
    from lipsync_studio.core.shape_model import ShapeModel
    from lipsync_studio.data.corpus import Utterance, read_corpus

    total = sum(len(sp["train_utterances"]) for sp in speakers)
    done = 0
    utterances: list[Utterance] = []
    for sp in speakers:
        offset = done

        def step(i: int, _: int, offset: int = offset) -> None:
            if progress:
                progress(offset + i, total)

        corpus = read_corpus(
            corpus_root(model, sp),
            feature_config=replace(model.feature_config, vtln_warp=float(sp.get("warp", 1.0))),
            names=[str(n) for n in sp["train_utterances"]],
            progress=step,
            augment_copies=int(sp.get("copies", model.meta.get("augment_copies", 0))),
            random_state=int(model.meta.get("random_state", 0)),
            speaker=str(sp["name"]),
        )
        utterances += corpus.utterances
        done += len(sp["train_utterances"])
    faces = None
    if isinstance(model.visual_model, ShapeModel):
        faces = {str(sp["name"]): face for sp, face in zip(speakers, model.visual_model.faces_, strict=False)}
    return make_segments(utterances, model.visual_model, model.feature_config, faces=faces)
