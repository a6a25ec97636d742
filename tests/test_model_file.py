"""Model files: round trip, and refusing corrupt, truncated, wrong-version and pickle files."""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.errors import ModelFileError
from lipsync_studio.io.model_file import load_model, save_model


def test_round_trip_converts_identically(small_model, small_corpus, tmp_path: Path) -> None:
    path = save_model(small_model, tmp_path / "m.npz")
    loaded = load_model(path)
    mfcc = small_corpus.utterances[1].mfcc
    for method in small_model.methods:
        np.testing.assert_allclose(
            loaded.convert(mfcc, method), small_model.convert(mfcc, method), atol=1e-12
        )
    np.testing.assert_allclose(loaded.neutral, small_model.neutral)
    assert loaded.histories == small_model.histories


def test_truncated_and_corrupt(small_model, tmp_path: Path) -> None:
    path = save_model(small_model, tmp_path / "m.npz")
    data = path.read_bytes()
    (tmp_path / "t.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="corrupt or truncated"):
        load_model(tmp_path / "t.npz")
    (tmp_path / "r.npz").write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(ModelFileError):
        load_model(tmp_path / "r.npz")
    with pytest.raises(ModelFileError, match="no such model file"):
        load_model(tmp_path / "missing.npz")


def test_wrong_version(small_model, tmp_path: Path) -> None:
    arrays = small_model.to_arrays()
    header = json.loads(str(arrays["header"]))
    header["version"] = 99
    arrays["header"] = np.array(json.dumps(header))
    np.savez(tmp_path / "v.npz", **arrays)
    with pytest.raises(ModelFileError, match="version 99 is not supported"):
        load_model(tmp_path / "v.npz")


class _Payload:
    def __reduce__(self):
        return (Path.touch, (Path(_MARKER[0]),))


_MARKER: list[str] = []


def test_pickle_payload_is_refused_and_never_runs(small_model, tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    _MARKER[:] = [str(marker)]
    arrays = small_model.to_arrays()
    path = tmp_path / "evil.npz"
    np.savez(path, **arrays)
    # Add an object array whose unpickling would create the marker file.
    with zipfile.ZipFile(path, "a") as zf:
        with zf.open("payload.npy", "w") as fh:
            np.lib.format.write_array(fh, np.array([_Payload()], dtype=object), allow_pickle=True)
    with pytest.raises(ModelFileError, match="pickled"):
        load_model(path)
    assert not marker.exists()
    # Sanity check of the test itself: unpickling the payload does create the marker.
    pickle.loads(pickle.dumps(_Payload()))
    assert marker.exists()


def test_model_for_another_corpus_kind(small_model, tmp_path: Path) -> None:
    arrays = small_model.to_arrays()
    header = json.loads(str(arrays["header"]))
    header["kind"] = "features"
    arrays["header"] = np.array(json.dumps(header))
    np.savez(tmp_path / "k.npz", **arrays)
    with pytest.raises(ModelFileError):
        load_model(tmp_path / "k.npz")
