"""Bad heads through ``load_head`` and `lipsync convert --head`: deltas, vertices, landmarks,
triangles, uvs, versions and pickles in the npz, and OBJ folder heads, each one line naming the
file and exit 2, writing nothing."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bad_input_helpers import Run, listing, npz_arrays

from lipsync_studio.data.heads import load_head
from lipsync_studio.errors import HeadError
from lipsync_studio.resources import default_head_path

pytestmark = pytest.mark.usefixtures("bundled_model_read_once")


def _head_arrays() -> dict[str, Any]:
    """A fresh dict of the default head's arrays (edits replace entries, never write into them)."""
    return dict(npz_arrays(default_head_path()))


def _dense(arrays: dict[str, Any]) -> np.ndarray:
    from lipsync_studio.data.heads import expand_sparse_deltas

    return expand_sparse_deltas(
        arrays["delta_offsets"], arrays["delta_vertices"], arrays["delta_values"], len(arrays["neutral"])
    )


def _head_edit(edit: Callable[[dict[str, Any]], None]) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        arrays = _head_arrays()
        edit(arrays)
        np.savez(path, **arrays)

    return make


def _set(key: str, value: Callable[[dict[str, Any]], object]) -> Callable[[dict[str, Any]], None]:
    def edit(arrays: dict[str, Any]) -> None:
        arrays[key] = np.asarray(value(arrays))

    return edit


def _dense_deltas(transform: Callable[[np.ndarray], np.ndarray]) -> Callable[[dict[str, Any]], None]:
    def edit(arrays: dict[str, Any]) -> None:
        deltas = transform(_dense(arrays))
        for k in ("delta_offsets", "delta_vertices", "delta_values"):
            arrays.pop(k)
        arrays["deltas"] = deltas

    return edit


def _nan_at(value: float) -> Callable[[np.ndarray], np.ndarray]:
    def put(d: np.ndarray) -> np.ndarray:
        d = d.copy()
        d[0, 100, 1] = value
        return d

    return put


def _nan_value(arrays: dict[str, Any]) -> None:
    v = arrays["delta_values"].copy()
    v[len(v) // 2, 0] = np.nan
    arrays["delta_values"] = v


BAD_HEADS: dict[str, tuple[Callable[[dict[str, Any]], None], str]] = {
    "dense deltas for fewer vertices": (_dense_deltas(lambda d: d[:, :-10]), "blendshape deltas must be"),
    "dense deltas for one blendshape fewer": (_dense_deltas(lambda d: d[:-1]), "blendshape deltas must be"),
    "sparse delta vertex beyond the mesh": (
        _set(
            "delta_vertices",
            lambda a: np.where(
                np.arange(len(a["delta_vertices"])) == 5, len(a["neutral"]), a["delta_vertices"]
            ),
        ),
        "delta vertex indices",
    ),
    "offsets for more blendshapes than names": (
        _set("blendshape_names", lambda a: a["blendshape_names"][:-1]),
        "deltas",
    ),
    "NaN dense delta": (_dense_deltas(_nan_at(np.nan)), "non-finite deltas in blendshapes jawOpen"),
    "inf dense delta": (_dense_deltas(_nan_at(np.inf)), "non-finite deltas in blendshapes jawOpen"),
    "NaN sparse delta": (_nan_value, "non-finite deltas"),
    "NaN neutral vertex": (
        _set("neutral", lambda a: np.where(np.arange(len(a["neutral"]))[:, None] == 3, np.nan, a["neutral"])),
        "non-finite vertex",
    ),
    "landmark index = N": (
        _set("landmark_vertices", lambda a: np.r_[a["landmark_vertices"][:-1], len(a["neutral"])]),
        "landmark vertex indices must lie",
    ),
    "landmark index -1": (
        _set("landmark_vertices", lambda a: np.r_[-1, a["landmark_vertices"][1:]]),
        "landmark vertex indices must lie",
    ),
    "landmark index 10**9": (
        _set("landmark_vertices", lambda a: np.r_[a["landmark_vertices"][:-1], 10**9]),
        "landmark vertex indices must lie",
    ),
    "67 landmarks": (_set("landmark_vertices", lambda a: a["landmark_vertices"][:67]), "need 68 landmark"),
    "triangle beyond the mesh": (
        _set("triangles", lambda a: np.r_[a["triangles"], [[0, 1, len(a["neutral"])]]]),
        "triangle",
    ),
    "uv for fewer vertices": (
        _set("uv", lambda a: np.zeros((len(a["neutral"]) - 1, 2), np.float32)),
        "uv must be",
    ),
    "another format version": (_set("version", lambda a: 7), "version 7"),
    "pickled names": (
        _set("blendshape_names", lambda a: np.array(list(a["blendshape_names"]), dtype=object)),
        "pickled",
    ),
}


@pytest.mark.parametrize("case", list(BAD_HEADS))
def test_bad_heads(case: str, tmp_path: Path, short_wav: Path, cli: Callable[..., Run]) -> None:
    edit, fragment = BAD_HEADS[case]
    head = tmp_path / "bad_head.npz"
    _head_edit(edit)(head)
    with pytest.raises(HeadError, match=None) as info:
        load_head(head)
    assert fragment in str(info.value) and "bad_head.npz" in str(info.value)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli(
        "convert", short_wav, "-o", out_dir / "w.json", "--head", head, "--fbx", out_dir / "w.fbx"
    ).error_line("convert")
    assert fragment in line and "bad_head.npz" in line
    assert listing(out_dir) == set()


def _obj(path: Path, vertices: np.ndarray, faces: np.ndarray | None) -> None:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    if faces is not None:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def _grid_head_folder(root: Path, shape_vertices: int, bad_value: float | None = None) -> Path:
    """A 10 x 10 sheet with landmarks on its first 68 vertices and one blendshape."""
    root.mkdir()
    xs, ys = np.meshgrid(np.arange(10.0), np.arange(10.0))
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(100)], axis=1)
    quads = [(r * 10 + c, r * 10 + c + 1, (r + 1) * 10 + c) for r in range(9) for c in range(9)]
    _obj(root / "neutral.obj", v, np.array(quads))
    moved = v[:shape_vertices].copy()
    moved[:, 2] += 0.5
    if bad_value is not None:
        moved[7, 1] = bad_value
    _obj(root / "jawOpen.obj", moved, np.array(quads) if shape_vertices == 100 else None)
    (root / "landmarks.json").write_text(json.dumps({"landmarks": list(range(68))}))
    return root


@pytest.mark.parametrize(
    ("shape_vertices", "bad_value", "fragment"),
    [(97, None, "jawOpen"), (100, float("nan"), "jawOpen")],
    ids=["blendshape OBJ with fewer vertices", "blendshape OBJ with a NaN vertex"],
)
def test_bad_obj_folder_heads(
    shape_vertices: int,
    bad_value: float | None,
    fragment: str,
    tmp_path: Path,
    short_wav: Path,
    cli: Callable[..., Run],
) -> None:
    folder = _grid_head_folder(tmp_path / "sheet", shape_vertices, bad_value)
    with pytest.raises(HeadError) as info:
        load_head(folder)
    assert fragment in str(info.value)
    line = cli("convert", short_wav, "-o", tmp_path / "w.json", "--head", folder).error_line("convert")
    assert fragment in line and "sheet" in line
    assert not (tmp_path / "w.json").exists()


def test_the_sheet_head_itself_is_valid(tmp_path: Path) -> None:
    """The OBJ builder above makes a loadable head when nothing is wrong with it."""
    head = load_head(_grid_head_folder(tmp_path / "sheet", 100))
    assert head.n_vertices == 100 and head.blendshape_names == ("jawOpen",)
    np.testing.assert_allclose(head.deltas[0, :, 2], 0.5, atol=1e-6)
