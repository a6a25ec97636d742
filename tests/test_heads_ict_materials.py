"""The materials the ICT-FaceKit loader derives from the geometry (iris, pupil, lips), and the
derivation leaving a head that has them alone."""

from __future__ import annotations

import numpy as np
import pytest

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads import KIND_COLORS, derive_untextured_materials
from lipsync_studio.errors import HeadError


def _kinds(head: Head) -> np.ndarray:
    return np.array([m.kind for m in head.materials])[head.face_material]


def test_ict_iris_and_pupil_sit_at_the_front_of_each_eyeball(ict_head: Head) -> None:
    derived = ict_head.extras["derived_materials"]
    assert isinstance(derived, dict)
    eyes = derived["eyes"]
    assert isinstance(eyes, list) and len(eyes) == 2
    kinds = _kinds(ict_head)
    centroids = ict_head.neutral[ict_head.triangles].mean(axis=1)
    eye_faces = np.isin(kinds, ["sclera", "iris", "pupil"])
    sides = []
    for eye in eyes:
        centre = np.asarray(eye["centre"])
        radius = float(eye["radius"])
        # the two eyeballs are found apart, at plausible eye positions and sizes (cm)
        assert 1.0 < radius < 2.0 and 2.0 < abs(centre[0]) < 4.5
        mine = eye_faces & (np.linalg.norm(centroids - centre, axis=1) < 1.5 * radius)
        direction = centroids - centre
        cos = direction[:, 2] / np.linalg.norm(direction, axis=1)
        iris, pupil, sclera = mine & (kinds == "iris"), mine & (kinds == "pupil"), mine & (kinds == "sclera")
        # angles from the outer shell's centre; the inner shell's lies 0.1 cm deeper
        assert np.all(cos[iris] > np.cos(np.radians(30.0))) and np.all(cos[pupil] > np.cos(np.radians(12.0)))
        assert np.all(cos[sclera] < np.cos(np.radians(22.0)))
        # the frontmost point of the eyeball is pupil, and the pupil is centred on the eyeball
        assert kinds[np.flatnonzero(mine)[np.argmax(centroids[mine, 2])]] == "pupil"
        np.testing.assert_allclose(centroids[pupil, :2].mean(axis=0), centre[:2], atol=0.1)
        assert 0 < pupil.sum() < iris.sum() < sclera.sum()
        counts = eye["triangles"]
        assert isinstance(counts, dict)
        assert (counts["iris"], counts["pupil"]) == (int(iris.sum()), int(pupil.sum()))
        sides.append(np.sign(centre[0]))
    assert sorted(sides) == [-1.0, 1.0]
    # only the derived caps are iris: the kit's whole-sphere iris shells were split up
    assert not np.any((kinds == "iris") & ~eye_faces)


def test_ict_lips_lie_inside_the_outer_lip_contour(ict_head: Head) -> None:
    kinds = _kinds(ict_head)
    lips = kinds == "lips"
    lm = ict_head.neutral[ict_head.landmark_vertices]
    centroids = ict_head.neutral[ict_head.triangles[lips]].mean(axis=1)
    assert 200 < lips.sum() < 3000
    # within the mouth corners (48, 54) and between the top of the upper lip and the bottom of the
    # lower lip, in front of every tooth
    assert np.all((centroids[:, 0] > lm[48, 0]) & (centroids[:, 0] < lm[54, 0]))
    assert np.all((centroids[:, 1] > lm[48:60, 1].min()) & (centroids[:, 1] < lm[48:60, 1].max()))
    teeth_front = ict_head.neutral[np.unique(ict_head.triangles[kinds == "teeth"]), 2].max()
    assert np.all(centroids[:, 2] > teeth_front)
    # the middle of both lips (inner-lip landmarks 62, 66) is lips; the nose tip (30) and chin (8) are not
    for landmark, kind in ((62, "lips"), (66, "lips"), (30, "skin"), (8, "skin")):
        touching = np.any(ict_head.triangles == ict_head.landmark_vertices[landmark], axis=1)
        assert set(kinds[touching]) == {kind}, landmark
    derived = ict_head.extras["derived_materials"]
    assert isinstance(derived, dict) and isinstance(derived["lips"], dict)
    assert derived["lips"]["triangles"] == int(lips.sum())
    lip_material = next(m for m in ict_head.materials if m.kind == "lips")
    assert lip_material.color == KIND_COLORS["lips"]


def test_derivation_leaves_existing_parts_alone(ict_head: Head) -> None:
    face_material, materials, derived = derive_untextured_materials(
        ict_head.neutral,
        ict_head.triangles,
        ict_head.face_material,
        ict_head.materials,
        ict_head.landmark_vertices,
    )
    assert derived["eyes"] == [] and derived["lips"] is None
    np.testing.assert_array_equal(face_material, ict_head.face_material)
    assert materials == ict_head.materials
    with pytest.raises(HeadError, match="pupil_half_angle"):
        derive_untextured_materials(
            ict_head.neutral,
            ict_head.triangles,
            ict_head.face_material,
            ict_head.materials,
            ict_head.landmark_vertices,
            iris_half_angle=5.0,
            pupil_half_angle=9.0,
        )
