"""Bad corpora through `lipsync train` and `lipsync evaluate`: each fault one line and exit 2 on
its own line, writing nothing; one all-NaN track is skipped and reported; and a features model
and a landmarks corpus (or the other way round) say what is wrong."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bad_input_helpers import MARKER, Payload, Run, listing, track_names, track_weights

from lipsync_studio.cli import main
from lipsync_studio.io.model_file import load_model

pytestmark = pytest.mark.usefixtures("bundled_model_read_once")


CORPUS_UTTS = ("bbaf2n", "bbaf3s", "bbal6n")

TINY_TRAIN = (
    "--mixtures", "2", "--aux-mixtures", "2", "--history", "1", "--histories", "1",
    "--max-iter", "3", "--em-subsample", "2", "--jobs", "1",
)  # fmt: skip


def _copy_corpus(grid_utts: Path, root: Path, names: tuple[str, ...] = CORPUS_UTTS) -> Path:
    root.mkdir(exist_ok=True)
    for n in names:
        for ext in (".wav", ".npz", ".align"):
            shutil.copyfile(grid_utts / f"{n}{ext}", root / f"{n}{ext}")
    return root


def _edit_npz(path: Path, **changes: object) -> None:
    with np.load(path, allow_pickle=False) as z:
        arrays: dict[str, Any] = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            arrays.pop(k, None)
        else:
            arrays[k] = v(arrays[k]) if callable(v) else v
    path.unlink()
    np.savez(path, **arrays)


def _features_npz(path: Path) -> None:
    with np.load(path, allow_pickle=False) as z:
        n = len(z["landmarks"])
    path.unlink()
    np.savez(path, features=np.full((n, 3), 0.5), fps=25.0, names=np.array(["a", "b", "c"]))


def _remove(root: Path, pattern: str) -> None:
    for p in root.glob(pattern):
        p.unlink()


def _only_align(root: Path) -> None:
    _remove(root, "*.wav")
    _remove(root, "*.npz")


def _all_nan(root: Path) -> None:
    for p in root.glob("*.npz"):
        _edit_npz(p, landmarks=lambda a: np.full_like(a, np.nan))


def _pickled_npz(path: Path) -> None:
    with np.load(path, allow_pickle=False) as z:
        arrays: dict[str, Any] = {k: z[k] for k in z.files}
    arrays["landmarks"] = np.array([Payload()], dtype=object)
    MARKER[:] = [str(path.with_name("payload-ran"))]
    np.savez(path, **arrays)


CorpusEdit = Callable[[Path], object]
U0, U1 = CORPUS_UTTS[0], CORPUS_UTTS[1]

BAD_CORPORA: dict[str, tuple[CorpusEdit, str]] = {
    "empty folder": (lambda r: _remove(r, "*"), "empty"),
    "only .align files": (_only_align, "empty"),
    "wav without its npz": (lambda r: (r / f"{U1}.npz").unlink(), f"{U1}.npz is missing"),
    "npz without its wav": (lambda r: (r / f"{U1}.wav").unlink(), f"{U1}.wav is missing"),
    "track twice as long (fps wrong)": (lambda r: _edit_npz(r / f"{U1}.npz", fps=12.5), "check the fps"),
    "track of half the audio": (
        lambda r: _edit_npz(r / f"{U1}.npz", landmarks=lambda a: a[: len(a) // 2]),
        "lasts",
    ),
    "every track all NaN": (_all_nan, "no usable utterances"),
    "67 landmarks": (lambda r: _edit_npz(r / f"{U1}.npz", landmarks=lambda a: a[:, :67]), "(T, 68, 2)"),
    "3-D landmarks": (
        lambda r: _edit_npz(r / f"{U1}.npz", landmarks=lambda a: np.concatenate([a, a[..., :1]], axis=2)),
        "(T, 68, 2)",
    ),
    "no fps": (lambda r: _edit_npz(r / f"{U1}.npz", fps=None), "fps"),
    "fps zero": (lambda r: _edit_npz(r / f"{U1}.npz", fps=0.0), "fps must be positive"),
    "fps NaN": (lambda r: _edit_npz(r / f"{U1}.npz", fps=float("nan")), "fps must be positive"),
    "no track at all": (lambda r: _edit_npz(r / f"{U1}.npz", landmarks=None), "needs a 'landmarks'"),
    "npz of random bytes": (
        lambda r: (r / f"{U1}.npz").write_bytes(np.random.default_rng(6).bytes(5000)),
        f"{U1}.npz",
    ),
    "wav of random bytes": (
        lambda r: (r / f"{U1}.wav").write_bytes(np.random.default_rng(7).bytes(5000)),
        f"{U1}.wav",
    ),
    "empty wav": (lambda r: (r / f"{U1}.wav").write_bytes(b""), f"{U1}.wav"),
    "npz with a pickle payload": (lambda r: _pickled_npz(r / f"{U1}.npz"), "pickled"),
    "landmarks and features mixed": (lambda r: _features_npz(r / f"{U1}.npz"), "but the corpus so far holds"),
}


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_the_error_starts_its_own_line(
    command: str, grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    root = _copy_corpus(grid_utts, tmp_path / "corpus")
    _edit_npz(root / f"{U1}.npz", fps=12.5)
    args = ["-o", tmp_path / "m.npz", *TINY_TRAIN] if command == "train" else []
    run = cli(command, root, *args)
    run.error_line(command)
    assert any(ln.startswith(f"lipsync {command}: error: ") for ln in run.lines()), run.err


@pytest.mark.parametrize("command", ["train", "evaluate"])
@pytest.mark.parametrize("case", list(BAD_CORPORA))
def test_bad_corpora(
    case: str, command: str, grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    edit, fragment = BAD_CORPORA[case]
    root = _copy_corpus(grid_utts, tmp_path / "corpus")
    edit(root)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    args = ["-o", out_dir / "m.npz", *TINY_TRAIN] if command == "train" else []
    line = cli(command, root, *args).error_line(command)
    assert fragment in line
    assert listing(out_dir) == set()
    assert not (root / "payload-ran").exists()


def test_missing_corpus_folder(tmp_path: Path, cli: Callable[..., Run]) -> None:
    for command, extra in (("train", ["-o", tmp_path / "m.npz"]), ("evaluate", [])):
        line = cli(command, tmp_path / "no-corpus", *extra).error_line(command)
        assert "no-corpus" in line and "no such corpus folder" in line
    assert not (tmp_path / "m.npz").exists()


def test_one_all_nan_track_is_skipped_and_reported(
    grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    root = _copy_corpus(grid_utts, tmp_path / "corpus")
    _edit_npz(root / f"{U1}.npz", landmarks=lambda a: np.full_like(a, np.nan))
    run = cli("train", root, "-o", tmp_path / "m.npz", *TINY_TRAIN)
    assert run.code == 0, run.err
    assert f"{U1}.npz: every visual frame is NaN" in run.err
    model = load_model(tmp_path / "m.npz")
    assert model.meta["frames"] > 0 and f"skipped 1: {U1}.npz" in model.meta["report"]
    run = cli("evaluate", root, "--json", "--methods", "conventional,proposed")
    assert run.code == 0, run.err
    result = json.loads(run.out)
    assert result["utterances"] == len(CORPUS_UTTS) - 1
    assert all(np.isfinite(m["rmse"]) for m in result["methods"].values())


def test_unknown_evaluate_method(grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]) -> None:
    root = _copy_corpus(grid_utts, tmp_path / "corpus", names=(U0,))
    line = cli("evaluate", root, "--methods", "proposed,psychic").error_line("evaluate")
    assert "psychic" in line


@pytest.fixture(scope="session")
def features_model(grid_utts: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A model trained through the CLI on a features corpus (rig-like weights, 25 fps)."""
    root = tmp_path_factory.mktemp("features")
    corpus = _copy_corpus(grid_utts, root / "corpus")
    for npz in corpus.glob("*.npz"):
        with np.load(npz, allow_pickle=False) as z:
            lm = np.asarray(z["landmarks"], dtype=np.float64)
        ok = np.all(np.isfinite(lm), axis=(1, 2))
        lm[~ok] = lm[ok].mean(axis=0)
        gap = (lm[:, 66, 1] - lm[:, 62, 1]) / np.linalg.norm(lm[:, 45] - lm[:, 36], axis=1)
        feats = np.clip(np.stack([gap * 3, 0.5 + 0 * gap, 1 - gap * 3], axis=1), 0, 1)
        npz.unlink()
        np.savez(npz, features=feats, fps=25.0, names=np.array(["open", "mid", "closed"]))
    path = root / "features_model.npz"
    code = main(["train", str(corpus), "-o", str(path), *TINY_TRAIN])
    assert code == 0
    return path


def test_a_features_model_on_a_landmarks_corpus(
    features_model: Path, grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    assert load_model(features_model).kind == "features"
    root = _copy_corpus(grid_utts, tmp_path / "corpus", names=(U0,))
    line = cli("evaluate", root, "--model", features_model).error_line("evaluate")
    assert "landmarks corpus" in line and "features corpus" in line


def test_the_landmarks_model_on_a_features_corpus(
    grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    root = _copy_corpus(grid_utts, tmp_path / "corpus", names=(U0,))
    _features_npz(root / f"{U0}.npz")
    line = cli("evaluate", root).error_line("evaluate")
    assert "features corpus" in line and "landmarks corpus" in line


def test_a_features_model_converts_to_its_own_channels(
    features_model: Path, short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    run = cli("convert", short_wav, "-o", tmp_path / "w.json", "--model", features_model)
    assert run.code == 0, run.err
    assert track_names(tmp_path / "w.json") == ["open", "mid", "closed"]
    w = track_weights(tmp_path / "w.json")
    assert w.shape == (30, 3) and w.min() >= 0.0 and w.max() <= 1.0


def test_a_features_model_with_a_head_export_says_what_is_wrong(
    features_model: Path, short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli(
        "convert", short_wav, "-o", out_dir / "w.json", "--model", features_model,
        "--head", "default", "--fbx", out_dir / "w.fbx",
    ).error_line("convert")  # fmt: skip
    assert "give a head" not in line
    assert listing(out_dir) == set()
