"""Shared fixtures: the seeded rng, the shared data folder, and a small real-data model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from shared_data import require_shared


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def grid_utts() -> Path:
    return require_shared("grid_s1", "utts")


@pytest.fixture(scope="session")
def grid_names(grid_utts: Path) -> list[str]:
    """Utterance names in a fixed shuffled order (the same split in every test)."""
    names = sorted(p.stem for p in grid_utts.glob("*.npz"))
    np.random.default_rng(0).shuffle(names)
    return names


@pytest.fixture(scope="session")
def small_corpus(grid_utts: Path, grid_names: list[str]):  # type: ignore[no-untyped-def]
    from lipsync_studio.data.corpus import read_corpus

    return read_corpus(grid_utts, names=grid_names[:120])


@pytest.fixture(scope="session")
def small_model(small_corpus):  # type: ignore[no-untyped-def]
    """A model trained on 120 real utterances with few mixtures: enough to test behaviour."""
    from lipsync_studio.config import TrainConfig
    from lipsync_studio.core.model import train_model

    cfg = TrainConfig(mixtures=4, aux_mixtures=8, history=5, histories=(3, 5), max_iter=30, em_subsample=2)
    return train_model(small_corpus.utterances, small_corpus.kind, train_config=cfg)
