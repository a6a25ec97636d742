"""The default head: its file, where and which way each of its 39 blendshapes moves, and its
landmarks against GRID's layout and ICT-FaceKit's."""

from __future__ import annotations

import numpy as np
import pytest
from shared_data import require_shared

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads import load_head
from lipsync_studio.resources import default_head_path, shared_data_dir

GRID_UTTS = shared_data_dir() / "grid_s1" / "utts"


@pytest.fixture(scope="module")
def default() -> Head:
    return load_head()


ALL_39 = (
    "jawOpen jawForward jawLeft jawRight mouthClose mouthFunnel mouthPucker mouthLeft mouthRight "
    "mouthSmile_L mouthSmile_R mouthFrown_L mouthFrown_R mouthDimple_L mouthDimple_R mouthStretch_L "
    "mouthStretch_R mouthRollLower mouthRollUpper mouthShrugLower mouthShrugUpper mouthPress_L "
    "mouthPress_R mouthLowerDown_L mouthLowerDown_R mouthUpperUp_L mouthUpperUp_R cheekPuff "
    "cheekSquint_L cheekSquint_R noseSneer_L noseSneer_R browDown_L browDown_R browInnerUp "
    "browOuterUp_L browOuterUp_R eyeBlink_L eyeBlink_R"
).split()


def _delta(head: Head, name: str) -> np.ndarray:
    return head.deltas[head.blendshape_names.index(name)]


def test_default_head_file(default: Head) -> None:
    path = default_head_path()
    assert path.stat().st_size < 2.5e6
    assert default.n_vertices >= 5000
    assert sorted(default.blendshape_names) == sorted(ALL_39)
    kinds = {m.kind for m in default.materials}
    assert {"skin", "lips", "teeth", "gums", "tongue", "mouth", "sclera", "iris", "pupil", "brows"} <= kinds
    used = {default.materials[i].kind for i in np.unique(default.face_material)}
    assert {"skin", "lips", "teeth", "gums", "tongue", "mouth", "sclera", "iris", "pupil", "brows"} <= used


def _moved_centroid(head: Head, name: str) -> tuple[np.ndarray, float]:
    d = np.linalg.norm(_delta(head, name), axis=1)
    return (head.neutral * d[:, None]).sum(axis=0) / d.sum(), float(d.max())


# (x sign, y range of the displacement-weighted centroid) for each shape; the default head's
# mouth slit is at y = -3.2, eyes at y = 3.45, brows near y = 6.
REGIONS: dict[str, tuple[int, float, float]] = {
    **{n: (0, -8.0, -1.5) for n in ("jawOpen", "jawForward", "jawLeft", "jawRight")},
    **{
        n: (0, -5.0, -1.5)
        for n in (
            "mouthClose",
            "mouthFunnel",
            "mouthPucker",
            "mouthLeft",
            "mouthRight",
            "mouthRollLower",
            "mouthRollUpper",
            "mouthShrugUpper",
        )
    },
    "mouthShrugLower": (0, -6.5, -3.0),
    "cheekPuff": (0, -4.0, 0.0),
    "browInnerUp": (0, 4.5, 7.5),
}
for _stem, _lo, _hi in (
    ("mouthSmile", -4.5, -1.0),
    ("mouthFrown", -5.0, -2.0),
    ("mouthDimple", -5.0, -2.0),
    ("mouthStretch", -5.0, -2.0),
    ("mouthPress", -5.0, -1.5),
    ("mouthLowerDown", -5.5, -3.1),
    ("mouthUpperUp", -3.2, -1.0),
    ("cheekSquint", 0.8, 3.0),
    ("noseSneer", -1.5, 1.5),
    ("browDown", 4.5, 7.5),
    ("browOuterUp", 4.5, 7.5),
    ("eyeBlink", 2.8, 5.0),
):
    REGIONS[f"{_stem}_L"] = (1, _lo, _hi)
    REGIONS[f"{_stem}_R"] = (-1, _lo, _hi)


@pytest.mark.parametrize("name", ALL_39)
def test_default_blendshape_region(default: Head, name: str) -> None:
    side, lo, hi = REGIONS[name]
    centroid, peak = _moved_centroid(default, name)
    assert 0.2 < peak < 5.0, f"{name} peak displacement {peak:.2f} cm"
    assert lo < centroid[1] < hi, f"{name} moves around y = {centroid[1]:.2f}, expected ({lo}, {hi})"
    if side:
        assert side * centroid[0] > 1.0, (
            f"{name} should move the {'left (+x)' if side > 0 else 'right (-x)'} side"
        )
        mirror = name[:-1] + ("R" if name.endswith("L") else "L")
        a = np.abs(_delta(default, name)).sum()
        b = np.abs(_delta(default, mirror)).sum()
        assert abs(a - b) < 0.02 * a, "left and right shapes must mirror each other"
    else:
        assert abs(centroid[0]) < 0.3 or name in ("jawLeft", "jawRight", "mouthLeft", "mouthRight")


def _lm_delta(head: Head, name: str) -> np.ndarray:
    return _delta(head, name)[head.landmark_vertices]


def test_jaw_open(default: Head, ict_head: Head) -> None:
    d = _lm_delta(default, "jawOpen")
    assert d[8, 1] < -1.5, "the chin (landmark 8) must drop"
    gap = d[62, 1] - d[66, 1]
    assert gap > 1.5, f"inner lips 62/66 must separate, got {gap:.2f} cm"
    assert np.linalg.norm(d[62]) < 0.2, "the upper inner lip stays with the skull"
    assert np.abs(_delta(default, "jawOpen")[default.neutral[:, 1] > 0.5]).max() < 0.05
    ict_chin = np.linalg.norm(_lm_delta(ict_head, "jawOpen")[8])
    ours = np.linalg.norm(d[8])
    assert 0.5 * ict_chin < ours < 1.5 * ict_chin, f"chin moves {ours:.2f} cm, ICT-FaceKit {ict_chin:.2f} cm"
    # the lower teeth ride with the jaw, the upper teeth do not
    kinds = np.array([m.kind for m in default.materials])[default.face_material]
    teeth = np.unique(default.triangles[kinds == "teeth"])
    lower = teeth[default.neutral[teeth, 1] < -3.5]
    upper = teeth[default.neutral[teeth, 1] > -3.25]
    jaw = _delta(default, "jawOpen")
    assert lower.size and upper.size
    assert np.all(jaw[lower, 1] < -0.5) and np.abs(jaw[upper]).max() < 1e-6


def test_eye_blink(default: Head) -> None:
    for name, side, upper_lid, lower_lid in (
        ("eyeBlink_L", 1, (43, 44), (46, 47)),
        ("eyeBlink_R", -1, (37, 38), (40, 41)),
    ):
        d = _delta(default, name)
        lm = _lm_delta(default, name)
        assert np.all(lm[list(upper_lid), 1] < -0.4), f"{name}: the upper lid margin must come down"
        gap_before = (
            default.landmarks_3d()[list(upper_lid), 1].mean()
            - default.landmarks_3d()[list(lower_lid), 1].mean()
        )
        after = default.landmarks_3d() + lm
        gap_after = after[list(upper_lid), 1].mean() - after[list(lower_lid), 1].mean()
        assert gap_after < 0.3 * gap_before
        moved = np.linalg.norm(d, axis=1) > 1e-4
        assert np.all(side * default.neutral[moved, 0] > 0), f"{name} moves only its own side"
        assert not np.any(moved & (default.neutral[:, 1] < 1.0)), f"{name} moves nothing below the eye"


@pytest.mark.parametrize(
    "name, landmark, axis, sign",
    [
        ("mouthSmile_L", 54, 1, 1),
        ("mouthSmile_R", 48, 1, 1),
        ("mouthSmile_L", 54, 0, 1),
        ("mouthFrown_L", 54, 1, -1),
        ("mouthFrown_R", 48, 1, -1),
        ("mouthDimple_L", 54, 2, -1),
        ("mouthStretch_L", 54, 0, 1),
        ("mouthStretch_R", 48, 0, -1),
        ("mouthPucker", 54, 0, -1),
        ("mouthPucker", 48, 0, 1),
        ("mouthPucker", 51, 2, 1),
        ("mouthFunnel", 51, 2, 1),
        ("mouthFunnel", 57, 1, -1),
        ("mouthFunnel", 51, 1, 1),
        ("mouthLeft", 62, 0, 1),
        ("mouthRight", 62, 0, -1),
        ("mouthClose", 66, 1, 1),
        ("mouthRollLower", 57, 2, -1),
        ("mouthRollUpper", 51, 2, -1),
        ("mouthShrugLower", 57, 1, 1),
        ("mouthShrugUpper", 51, 1, 1),
        ("mouthPress_L", 65, 1, 1),
        ("mouthPress_R", 67, 1, 1),
        ("mouthLowerDown_L", 56, 1, -1),
        ("mouthLowerDown_R", 58, 1, -1),
        ("mouthUpperUp_L", 52, 1, 1),
        ("mouthUpperUp_R", 50, 1, 1),
        ("noseSneer_L", 35, 1, 1),
        ("noseSneer_R", 31, 1, 1),
        ("browDown_L", 24, 1, -1),
        ("browDown_R", 19, 1, -1),
        ("browInnerUp", 21, 1, 1),
        ("browInnerUp", 22, 1, 1),
        ("browOuterUp_L", 26, 1, 1),
        ("browOuterUp_R", 17, 1, 1),
        ("jawForward", 8, 2, 1),
        ("jawLeft", 8, 0, 1),
        ("jawRight", 8, 0, -1),
    ],
)
def test_default_blendshape_direction(default: Head, name: str, landmark: int, axis: int, sign: int) -> None:
    move = _lm_delta(default, name)[landmark, axis]
    assert sign * move > 0.03, f"{name} moves landmark {landmark} along axis {axis} by {move:.3f} cm"


def test_cheek_shapes(default: Head) -> None:
    v = default.neutral
    puff = _delta(default, "cheekPuff")
    cheek = (np.abs(v[:, 0]) > 3.5) & (v[:, 1] > -4.0) & (v[:, 1] < -1.0) & (v[:, 2] > 5.0)
    assert np.all(np.sign(puff[cheek, 0]) == np.sign(v[cheek, 0])) and np.abs(puff[cheek, 0]).max() > 0.5
    squint = _delta(default, "cheekSquint_L")
    under_eye = (v[:, 0] > 2.5) & (v[:, 0] < 4.5) & (v[:, 1] > 1.0) & (v[:, 1] < 2.5) & (v[:, 2] > 7.0)
    assert squint[under_eye, 1].mean() > 0.1


def _similarity_align(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity transform of src (n, 2) onto dst (n, 2) (Umeyama)."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    u, s, vt = np.linalg.svd(a.T @ b)
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    scale = float((s * np.diag(d)).sum() / (a**2).sum())
    return scale * a @ rot + mu_d


def _grid_neutral() -> np.ndarray:
    """A GRID s1 rest shape: the first frame (silence before the command) of 40 utterances,
    aligned to the first and averaged, in image pixels with y down."""
    require_shared("grid_s1", "utts")
    files = sorted(GRID_UTTS.glob("*.npz"))[:40]
    shapes = []
    for f in files:
        with np.load(f, allow_pickle=False) as z:
            frame = z["landmarks"][0].astype(np.float64)
        if np.all(np.isfinite(frame)):
            shapes.append(frame)
    ref = shapes[0]
    return np.mean([_similarity_align(s, ref) for s in shapes], axis=0)


def _layout_error(head: Head, target: np.ndarray) -> float:
    projected = head.landmarks_3d()[:, :2] * np.array([1.0, -1.0])  # frontal camera, image y down
    aligned = _similarity_align(projected, target)
    iod = np.linalg.norm(target[36:42].mean(axis=0) - target[42:48].mean(axis=0))
    return float(np.linalg.norm(aligned - target, axis=1).mean() / iod)


def test_default_landmarks_match_grid_layout(default: Head, ict_head: Head) -> None:
    target = _grid_neutral()
    ours = _layout_error(default, target)
    theirs = _layout_error(ict_head, target)
    # 0.10 inter-ocular distances is about 4 px on GRID's 40 px inter-ocular span: a landmark in
    # the wrong place (an eye corner on the brow, a jaw point on the ear) costs far more, while
    # ICT-FaceKit, a scanned real head, itself sits at about 0.07 from this speaker.
    assert ours < 0.10, f"default head landmarks are {ours:.3f} IOD from GRID's layout (ICT: {theirs:.3f})"
    assert ours < theirs + 0.04
    # and the order is iBUG's: image-left is the subject's right (-x)
    lm = default.landmarks_3d()
    assert lm[0, 0] < 0 < lm[16, 0] and lm[36, 0] < lm[39, 0] < 0 < lm[42, 0] < lm[45, 0]
    assert lm[48, 0] < lm[51, 0] < lm[54, 0] and lm[51, 1] > lm[62, 1] >= lm[66, 1] > lm[57, 1]


def test_default_landmarks_sit_on_skin(default: Head) -> None:
    kinds = np.array([m.kind for m in default.materials])[default.face_material]
    surface = np.unique(default.triangles[np.isin(kinds, ["skin", "lips", "brows"])])
    assert np.all(np.isin(default.landmark_vertices, surface))
    assert len(set(default.landmark_vertices.tolist())) == 68


def test_default_head_npz_has_no_pickles() -> None:
    with np.load(default_head_path(), allow_pickle=False) as z:
        assert str(z["format"]) == "lipsync-studio.head"
        assert all(z[k].dtype != object for k in z.files)
        dense = z["neutral"].shape[0] * len(z["blendshape_names"])
        assert z["delta_vertices"].size < 0.5 * dense, "deltas are stored sparsely"
