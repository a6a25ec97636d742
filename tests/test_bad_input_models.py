"""Bad model files through ``load_model`` and `lipsync convert --model`: corrupt, truncated,
of another version or format, inconsistent, or missing, each one line and exit 2 writing
nothing; and a pickle payload is refused and never runs."""

from __future__ import annotations

import json
import pickle
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bad_input_helpers import MARKER, Payload, Run, bundled_arrays, listing

from lipsync_studio.errors import ModelFileError
from lipsync_studio.io.model_file import load_model
from lipsync_studio.resources import default_model_path

pytestmark = pytest.mark.usefixtures("bundled_model_read_once")


def _with_header(**changes: object) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        arrays = bundled_arrays()
        header = json.loads(str(arrays["header"]))
        header.update(changes)
        arrays["header"] = np.array(json.dumps(header))
        np.savez(path, **arrays)

    return make


def _with_arrays(edit: Callable[[dict[str, Any]], None]) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        arrays = bundled_arrays()
        edit(arrays)
        np.savez(path, **arrays)

    return make


def _truncated(fraction: float) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        data = default_model_path().read_bytes()
        path.write_bytes(data[: int(len(data) * fraction)])

    return make


def _nan_means(arrays: dict[str, Any]) -> None:
    key = next(k for k in arrays if k.endswith("/means"))
    arrays[key] = np.full_like(arrays[key], np.nan)


def _wrong_dims(arrays: dict[str, Any]) -> None:
    arrays["x_norm/mean"] = arrays["x_norm/mean"][:-3]
    arrays["x_norm/scale"] = arrays["x_norm/scale"][:-3]


def _drop(key: str) -> Callable[[dict[str, Any]], None]:
    def edit(arrays: dict[str, Any]) -> None:
        del arrays[key]

    return edit


def _zip_of_garbage(path: Path) -> None:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("header.npy", b"\x93NUMPY garbage that is not an array")


BAD_MODELS: dict[str, tuple[Callable[[Path], object], str]] = {
    "random bytes": (lambda p: p.write_bytes(np.random.default_rng(5).bytes(50_000)), "not a model file"),
    "text": (lambda p: p.write_text("model = 'very good'\n" * 100), "not a model file"),
    "empty": (lambda p: p.write_bytes(b""), "m.npz"),
    "a plain .npy array": (lambda p: np.save(open(p, "wb"), np.zeros(4)), "not a model file"),
    "truncated to 50%": (_truncated(0.5), "corrupt or truncated"),
    "truncated to 99%": (_truncated(0.99), "corrupt or truncated"),
    "truncated to 100 bytes": (_truncated(100 / 1e6), "m.npz"),
    "a zip of garbage": (_zip_of_garbage, "m.npz"),
    "version 2": (_with_header(version=2), "version 2 is not supported"),
    "version 0": (_with_header(version=0), "version 0 is not supported"),
    "another format": (_with_header(format="someone-else.model"), "not a Lipsync Studio model"),
    "unknown corpus kind": (_with_header(kind="pointclouds"), "unknown corpus kind"),
    "no header": (_with_arrays(_drop("header")), "no readable header"),
    "missing neutral": (_with_arrays(_drop("neutral")), "incomplete or inconsistent"),
    "NaN GMM means": (_with_arrays(_nan_means), "non-finite"),
    "inconsistent input size": (_with_arrays(_wrong_dims), "m.npz"),
}


@pytest.mark.parametrize("case", list(BAD_MODELS))
def test_bad_model_files(case: str, tmp_path: Path, short_wav: Path, cli: Callable[..., Run]) -> None:
    make, fragment = BAD_MODELS[case]
    model = tmp_path / "m.npz"
    make(model)
    with pytest.raises(ModelFileError, match=fragment):
        load_model(model)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli("convert", short_wav, "-o", out_dir / "w.json", "--model", model).error_line("convert")
    assert "m.npz" in line and fragment.lower() in line.lower()
    assert listing(out_dir) == set()


def test_missing_model_and_a_folder_as_model(
    tmp_path: Path, short_wav: Path, cli: Callable[..., Run]
) -> None:
    for model in (tmp_path / "nowhere.npz", tmp_path):
        line = cli("convert", short_wav, "-o", tmp_path / "w.json", "--model", model).error_line("convert")
        assert str(model) in line
    assert not (tmp_path / "w.json").exists()


@pytest.mark.parametrize("where", ["an extra entry", "the header", "a GMM's means"])
def test_a_pickle_payload_is_refused_and_never_runs(
    where: str, tmp_path: Path, short_wav: Path, cli: Callable[..., Run]
) -> None:
    marker = tmp_path / "payload-ran"
    MARKER[:] = [str(marker)]
    arrays = bundled_arrays()
    key = {
        "an extra entry": "payload",
        "the header": "header",
        "a GMM's means": next(k for k in arrays if k.endswith("/means")),
    }[where]
    arrays[key] = np.array([Payload()], dtype=object)
    path = tmp_path / "evil.npz"
    np.savez(path, **arrays)  # object arrays are pickled into the npz
    assert not marker.exists()
    with pytest.raises(ModelFileError, match="pickled"):
        load_model(path)
    line = cli("convert", short_wav, "-o", tmp_path / "w.json", "--model", path).error_line("convert")
    assert "pickled" in line and "evil.npz" in line
    line = cli("evaluate", tmp_path, "--model", path).error_line("evaluate")
    assert "pickled" in line and "evil.npz" in line
    assert not marker.exists(), "loading the model ran code from the file"
    assert not (tmp_path / "w.json").exists()
    # The test can fail: unpickling the stored entry does run it.
    with zipfile.ZipFile(path) as zf, zf.open(f"{key}.npy") as fh:
        np.lib.format.read_array(fh, allow_pickle=True)
    assert marker.exists()
    marker.unlink()
    pickle.loads(pickle.dumps(Payload()))
    assert marker.exists()
