"""Key shapes K (section 3.2): projection, similarity fit, y flip, activity, the real ICT head."""

from __future__ import annotations

import numpy as np
import pytest
from shared_data import require_shared

from lipsync_studio.core.key_shapes import (
    fit_similarity,
    key_shapes,
    project_frontal,
)
from lipsync_studio.errors import ParameterError


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


@pytest.fixture(scope="module")
def ict() -> dict[str, np.ndarray]:
    path = require_shared("ict_facekit", "ict_facekit_expressions.npz")
    with np.load(path) as z:
        lm = z["landmarks_multipie68"].astype(np.int64)
        return {
            "neutral": z["neutral"][lm].astype(np.float64),
            "deltas": z["expression_deltas"][:, lm].astype(np.float64),
            "names": np.asarray(z["expression_names"]),
        }


@pytest.fixture(scope="module")
def grid_neutral() -> np.ndarray:
    """A GRID s1 rest frame (the utterance starts in silence), centred: pixels, y down."""
    utts = require_shared("grid_s1", "utts")
    files = sorted(utts.glob("*.npz"))
    if not files:
        pytest.fail(f"no GRID landmark files (*.npz) in {utts}; check LIPSYNC_DATA")
    with np.load(files[0]) as z:
        frames = z["landmarks"].astype(np.float64)
    frames = frames[np.all(np.isfinite(frames), axis=(1, 2))]
    first = frames[0]
    return first - first.mean(axis=0)


def test_fit_similarity_recovers_known_transform(rng: np.random.Generator) -> None:
    src = rng.normal(size=(68, 2)) * 5.0
    rot = _rotation(0.7)
    dst = 3.5 * src @ rot.T + np.array([10.0, -4.0])
    t = fit_similarity(src, dst)
    assert t.scale == pytest.approx(3.5, rel=1e-12)
    np.testing.assert_allclose(t.rotation, rot, atol=1e-12)
    np.testing.assert_allclose(t.translation, [10.0, -4.0], atol=1e-10)
    np.testing.assert_allclose(t.apply(src), dst, atol=1e-10)


def test_fit_similarity_never_reflects(rng: np.random.Generator) -> None:
    src = rng.normal(size=(30, 2))
    mirrored = src * np.array([-1.0, 1.0])
    t = fit_similarity(src, mirrored)
    assert np.linalg.det(t.rotation) == pytest.approx(1.0)


def test_fit_similarity_rejects_bad_input() -> None:
    with pytest.raises(ParameterError):
        fit_similarity(np.zeros((68, 2)), np.ones((68, 2)))
    with pytest.raises(ParameterError):
        fit_similarity(np.full((68, 2), np.nan), np.ones((68, 2)))


def test_key_shapes_similarity_and_delta_form(rng: np.random.Generator) -> None:
    """A head whose projection is a known similarity of the speaker gives that transform back."""
    speaker = rng.normal(size=(68, 2)) * 20.0
    scale, rot, shift = 0.25, _rotation(-0.3), np.array([1.0, 2.0])
    # Invert speaker = scale * R p + shift to get the head's projection p, then lift to 3-D.
    projected = (speaker - shift) @ rot / scale
    head = np.column_stack([projected[:, 0], -projected[:, 1], rng.normal(size=68)])
    deltas = rng.normal(size=(4, 68, 3)) * 0.1
    ks = key_shapes(head, deltas, speaker)
    assert ks.transform.scale == pytest.approx(scale, rel=1e-10)
    np.testing.assert_allclose(ks.transform.rotation, rot, atol=1e-10)
    np.testing.assert_allclose(ks.projected_neutral, speaker, atol=1e-9)
    # Delta form: the projection of neutral + sum_j b_j delta_j minus the neutral's is K b.
    b = np.array([0.2, 0.0, 0.7, 1.0])
    moved = ks.transform.apply(project_frontal(head + np.einsum("j,jlc->lc", b, deltas)))
    np.testing.assert_allclose(ks.shape_delta(b), moved - ks.projected_neutral, atol=1e-9)


def test_y_axis_flip_and_z_ignored(rng: np.random.Generator) -> None:
    head = np.column_stack([rng.normal(size=(68, 2)), np.zeros(68)])
    speaker = project_frontal(head)
    deltas = np.zeros((3, 68, 3))
    deltas[0, 8, 1] = 0.5  # landmark 8 moves UP on the head (+y)
    deltas[1, :, 2] = 1.0  # pure depth: invisible to a frontal camera
    deltas[2, 30, 0] = 0.25
    ks = key_shapes(head, deltas, speaker)
    k0 = ks.K[:, 0].reshape(68, 2)
    assert k0[8, 1] == pytest.approx(-0.5)  # image y points down
    expected = np.zeros((68, 2))
    expected[8, 1] = -0.5
    np.testing.assert_allclose(k0, expected, atol=1e-12)
    assert not ks.active[1]
    assert np.all(ks.K[:, 1] == 0.0)
    assert ks.active[0] and ks.active[2]


def test_key_shapes_rejects_bad_shapes() -> None:
    with pytest.raises(ParameterError):
        key_shapes(np.zeros((67, 3)), np.zeros((2, 68, 3)), np.zeros((68, 2)))
    with pytest.raises(ParameterError):
        key_shapes(np.ones((68, 3)), np.zeros((2, 68, 2)), np.zeros((68, 2)))
    speaker = np.zeros((68, 2))
    speaker[0, 0] = np.nan
    with pytest.raises(ParameterError):
        key_shapes(np.ones((68, 3)), np.zeros((2, 68, 3)), speaker)


def test_ict_jaw_open_moves_chin_down_and_lips_apart(
    ict: dict[str, np.ndarray], grid_neutral: np.ndarray
) -> None:
    ks = key_shapes(ict["neutral"], ict["deltas"], grid_neutral)
    names = list(ict["names"])
    jaw = ks.K[:, names.index("jawOpen")].reshape(68, 2)
    # Aligned-frame pixels: GRID's inter-ocular distance is about 45 px, so the jaw drops by pixels.
    assert jaw[8, 1] > 5.0
    inner_gap_change = jaw[66, 1] - jaw[62, 1]
    assert inner_gap_change > 3.0
    # The head, once aligned, sits on the speaker's neutral to within a few pixels.
    fit_error = np.sqrt(np.mean(np.sum((ks.projected_neutral - grid_neutral) ** 2, axis=1)))
    assert fit_error < 5.0
    assert 3.0 < ks.transform.scale < 15.0  # cm -> px
    assert ks.active.all()
    norms = ks.column_norms_sq
    assert norms[names.index("jawOpen")] > 1000.0 > 10.0 > norms[names.index("eyeSquint_L")]


def test_ict_zeroed_blendshape_is_inactive(
    ict: dict[str, np.ndarray], grid_neutral: np.ndarray
) -> None:
    deltas = ict["deltas"].copy()
    names = list(ict["names"])
    j = names.index("mouthPucker")
    deltas[j] = 0.0
    ks = key_shapes(ict["neutral"], deltas, grid_neutral)
    assert not ks.active[j]
    assert np.all(ks.K[:, j] == 0.0)
    assert int(ks.active.sum()) == len(names) - 1
