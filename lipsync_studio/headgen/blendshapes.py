"""Blendshapes: smooth displacement fields named as the 39-shape set of section 3.2
(ARKit/ICT-FaceKit style: jawOpen, mouthSmile_L, ...); jawOpen rotates the lower face about a
hinge near the ears by the harmonic jaw weight."""

from __future__ import annotations

import numpy as np

from lipsync_studio.headgen.anatomy import (
    EYE_CENTRE_Z,
    JAW_HINGE,
    JAW_OPEN_DEGREES,
    MOUTH_HALF_WIDTH,
    MOUTH_Y,
)
from lipsync_studio.headgen.fields import Fields
from lipsync_studio.headgen.geometry import gauss, rotation_x, smoothstep
from lipsync_studio.headgen.sculpt import (
    LID_RADII,
    eye_region,
    eye_surface_z,
    fissure,
    lower_vermilion,
    upper_vermilion,
)


def _blink_delta(v: np.ndarray, side: float) -> np.ndarray:
    """eyeBlink: the upper lid slides down a little past the lower margin, staying in front of
    the eyeball; the lower lid rises a little behind it, so no gap is left between them."""
    dx, dy, blend = eye_region(v, side)
    y_up, y_lo, inside = fissure(dx, dy, side)
    top = LID_RADII[1] * np.sqrt(np.clip(1.0 - (dx / LID_RADII[0]) ** 2, 0.0, 1.0)) * 0.92
    closed = y_lo - 0.08
    # the snapped margin vertices sit at inside == 0 up to rounding: the tolerance takes them all
    upper_lid = (dy >= y_up - 0.02) & (inside <= 0.02) & (dy > y_lo + 0.02) & (np.abs(dx) < LID_RADII[0])
    span = np.maximum(top - y_up, 1e-3)
    dy_new = np.where(upper_lid & (dy < top), top - (top - dy) * (top - closed) / span, dy)
    lower_lid = (dy <= y_lo + 0.02) & (inside <= 0.02) & ~upper_lid
    dy_new = np.where(lower_lid, dy + 0.10 * smoothstep(-1.6, y_lo.min() if y_lo.size else 0.0, dy), dy_new)
    _, _, inside_new = fissure(dx, dy_new, side)
    moved = upper_lid | lower_lid
    z_old = EYE_CENTRE_Z + eye_surface_z(dx, dy, inside)
    z_new = EYE_CENTRE_Z + eye_surface_z(
        dx, dy_new, np.where(moved, np.minimum(inside_new, -0.2), inside_new)
    )
    # the recessed skin inside the fissure folds in behind the closed upper lid: left where it
    # was, its triangles to the lid's margin cut through the lid as dark dashes
    # (its upper half goes down with the upper lid's margin, its lower half with the lower lid)
    fold = (inside > 0.02) & ~moved & (np.abs(dx) < LID_RADII[0])
    fold_up = fold & (dy > 0.5 * (y_up + y_lo))
    dy_new = np.where(fold, np.where(fold_up, closed, y_lo + 0.01), dy_new)
    on_lid = EYE_CENTRE_Z + eye_surface_z(dx, dy_new, np.full_like(dx, -0.2))
    z_new = np.where(fold, on_lid - 0.15 * ~fold_up, z_new)
    moved = moved | fold
    d = np.zeros_like(v)
    d[:, 1] = (dy_new - dy) * blend * moved
    d[:, 2] = (z_new - z_old) * blend * moved
    return d


def teeth_clearance(v: np.ndarray, teeth_front: float) -> np.ndarray:
    """How far (cm) each point of v (N, 3) can move back and stay a little in front of the
    incisors' arch, whose front is at z = ``teeth_front`` on the mid-line; 0 behind it."""
    return np.clip(v[:, 2] - (teeth_front - 0.30 * v[:, 0] ** 2 + 0.15), 0.0, None)


def blendshape_deltas(
    v: np.ndarray,
    skin_idx: np.ndarray,
    fields: Fields,
    rigid_jaw: np.ndarray,
    jaw_weight: np.ndarray,
    *,
    teeth_front: float,
) -> dict[str, np.ndarray]:
    """Deltas (N, 3) per blendshape name for the whole head ``v``; ``teeth_front`` is the z (cm)
    of the front of the upper incisors, which the lips may roll back towards but not into."""
    n = len(v)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    on_skin = np.zeros(n, dtype=bool)
    on_skin[skin_idx] = True

    def skin_only(f: np.ndarray) -> np.ndarray:
        return np.where(on_skin, f, 0.0)

    def full(field_on_skin: np.ndarray) -> np.ndarray:
        out = np.zeros(n)
        out[skin_idx] = field_on_skin
        return out

    ul, ll = full(fields.upper_lip), full(fields.lower_lip)
    ur, lr = full(fields.upper_red), full(fields.lower_red)
    jw = jaw_weight
    lip_left = smoothstep(-1.2, 1.4, x)
    lip_right = smoothstep(1.2, -1.4, x)
    lips = np.maximum(ul, ll)
    mouth_area = skin_only(gauss(v, (0.0, MOUTH_Y - 0.3, 10.5), (2.2, 1.5, 2.5))) * (z > 6.0)

    def vec(w: np.ndarray, d: tuple[float, float, float]) -> np.ndarray:
        return w[:, None] * np.asarray(d)[None, :]

    shapes: dict[str, np.ndarray] = {}
    rot = rotation_x(JAW_OPEN_DEGREES)
    jaw_open = ((v - JAW_HINGE) @ rot.T + JAW_HINGE) - v
    shapes["jawOpen"] = jw[:, None] * jaw_open
    shapes["jawForward"] = vec(jw, (0.0, -0.07, 0.90))
    shapes["jawLeft"] = vec(jw, (0.75, 0.0, -0.05))
    shapes["jawRight"] = vec(jw, (-0.75, 0.0, -0.05))
    # mouthClose (as in ICT-FaceKit): the lips close against an open jaw, so jawOpen + mouthClose
    # at equal weights leaves the jaw down and the lips meeting where they meet at rest: on the
    # lower lip it undoes jawOpen exactly, and it never exceeds jawOpen on an ARKit rig.
    closing = np.where(rigid_jaw, 0.0, ll) * smoothstep(MOUTH_Y - 2.4, MOUTH_Y - 0.5, y)
    shapes["mouthClose"] = -(closing * jw)[:, None] * jaw_open

    corner_l = skin_only(gauss(v, (MOUTH_HALF_WIDTH, MOUTH_Y, 9.9), (0.95, 0.9, 1.2)))
    corner_r = skin_only(gauss(v, (-MOUTH_HALF_WIDTH, MOUTH_Y, 9.9), (0.95, 0.9, 1.2)))
    corner_wide_l = skin_only(gauss(v, (MOUTH_HALF_WIDTH + 0.3, MOUTH_Y, 9.6), (1.5, 1.3, 1.6)))
    corner_wide_r = skin_only(gauss(v, (-MOUTH_HALF_WIDTH - 0.3, MOUTH_Y, 9.6), (1.5, 1.3, 1.6)))
    toward_centre = -np.clip(x / MOUTH_HALF_WIDTH, -1.2, 1.2)

    funnel = vec(ur, (0.0, 0.36, 0.55)) + vec(lr, (0.0, -0.42, 0.55))
    funnel[:, 0] += 0.55 * toward_centre * np.maximum(lips, mouth_area) * smoothstep(4.2, 2.6, np.abs(x))
    funnel[:, 2] += 0.25 * mouth_area
    shapes["mouthFunnel"] = funnel
    pucker = vec(lips, (0.0, 0.0, 0.55)) + vec(mouth_area, (0.0, 0.0, 0.35))
    pucker[:, 0] += 0.75 * toward_centre * np.maximum(lips, mouth_area) * smoothstep(4.2, 2.6, np.abs(x))
    shapes["mouthPucker"] = pucker
    shift = skin_only(gauss(v, (0.0, MOUTH_Y - 0.2, 10.5), (2.4, 1.7, 2.8)))
    shapes["mouthLeft"] = vec(shift, (1.50, 0.0, -0.20))
    shapes["mouthRight"] = vec(shift, (-1.50, 0.0, -0.20))

    cheek_l = skin_only(gauss(v, (3.2, MOUTH_Y + 2.6, 8.6), (1.3, 1.2, 1.6)))
    cheek_r = skin_only(gauss(v, (-3.2, MOUTH_Y + 2.6, 8.6), (1.3, 1.2, 1.6)))
    shapes["mouthSmile_L"] = vec(corner_l, (0.70, 0.92, -0.42)) + vec(cheek_l, (0.08, 0.40, 0.22))
    shapes["mouthSmile_R"] = vec(corner_r, (-0.70, 0.92, -0.42)) + vec(cheek_r, (-0.08, 0.40, 0.22))
    shapes["mouthFrown_L"] = vec(corner_l, (0.08, -0.50, -0.05)) + vec(lr * lip_left, (0.0, -0.10, 0.05))
    shapes["mouthFrown_R"] = vec(corner_r, (-0.08, -0.50, -0.05)) + vec(lr * lip_right, (0.0, -0.10, 0.05))
    shapes["mouthDimple_L"] = vec(corner_l, (0.40, 0.08, -0.62))
    shapes["mouthDimple_R"] = vec(corner_r, (-0.40, 0.08, -0.62))
    shapes["mouthStretch_L"] = vec(corner_wide_l, (0.66, -0.36, -0.22)) + vec(
        ll * lip_left, (0.0, -0.22, 0.0)
    )
    shapes["mouthStretch_R"] = vec(corner_wide_r, (-0.66, -0.36, -0.22)) + vec(
        ll * lip_right, (0.0, -0.22, 0.0)
    )

    # Rolls and presses fold the red in towards the slit: the border travels, the slit itself
    # only goes back, so neither lip crosses the other and the red stays in front of the teeth.
    my = y - MOUTH_Y
    tu = np.clip(my / np.maximum(upper_vermilion(x), 0.05), 0.0, 1.4)
    tl = np.clip(-my / np.maximum(lower_vermilion(x), 0.05), 0.0, 1.4)
    upper_fold = np.maximum(ur, ul * smoothstep(2.2, 0.6, my)) * (my >= -0.3)
    lower_fold = np.maximum(lr, ll * smoothstep(-2.2, -0.6, my)) * (my <= 0.3)
    # how far back each lip vertex can go and stay clear of the teeth on their arch
    room = teeth_clearance(v, teeth_front)
    roll_l = vec(lower_fold, (0.0, 0.0, 0.0))
    roll_l[:, 2] = -lower_fold * np.minimum(0.50, room)
    roll_l[:, 1] += 0.95 * lower_fold * np.minimum(tl, 1.0) * (1.0 - 0.25 * np.maximum(tl - 1.0, 0.0))
    shapes["mouthRollLower"] = roll_l
    roll_u = vec(upper_fold, (0.0, 0.0, 0.0))
    roll_u[:, 2] = -upper_fold * np.minimum(0.45, room)
    roll_u[:, 1] -= 0.80 * upper_fold * np.minimum(tu, 1.0) * (1.0 - 0.25 * np.maximum(tu - 1.0, 0.0))
    shapes["mouthRollUpper"] = roll_u
    chin = skin_only(gauss(v, (0.0, MOUTH_Y - 3.2, 10.0), (1.8, 1.3, 2.0))) * (z > 6.0)
    # the lower lip pushed up lifts the upper one with it at the slit
    lift_upper = ul * smoothstep(1.4, 0.0, my) * (my >= -0.3)
    shapes["mouthShrugLower"] = (
        vec(ll, (0.0, 0.62, 0.40)) + vec(chin, (0.0, 0.45, 0.22)) + vec(lift_upper, (0.0, 0.62, 0.2))
    )
    shapes["mouthShrugUpper"] = vec(ul, (0.0, 0.42, 0.26))
    press_u = vec(upper_fold, (0.0, 0.0, -0.12))
    # pressed together, the lips thin and the slit between them rises a little
    press_u[:, 1] += upper_fold * (0.07 - 0.41 * np.minimum(tu, 1.0))
    press_l = vec(lower_fold, (0.0, 0.0, -0.12))
    press_l[:, 1] += lower_fold * (0.07 + 0.33 * np.minimum(tl, 1.0))
    shapes["mouthPress_L"] = (press_u + press_l) * lip_left[:, None]
    shapes["mouthPress_R"] = (press_u + press_l) * lip_right[:, None]
    shapes["mouthLowerDown_L"] = vec(ll * lip_left, (0.0, -0.55, -0.08))
    shapes["mouthLowerDown_R"] = vec(ll * lip_right, (0.0, -0.55, -0.08))
    shapes["mouthUpperUp_L"] = vec(ul * lip_left, (0.0, 0.68, 0.08))
    shapes["mouthUpperUp_R"] = vec(ul * lip_right, (0.0, 0.68, 0.08))

    puff_l = skin_only(gauss(v, (4.3, MOUTH_Y + 0.9, 6.8), (1.7, 1.8, 2.0)))
    puff_r = skin_only(gauss(v, (-4.3, MOUTH_Y + 0.9, 6.8), (1.7, 1.8, 2.0)))
    shapes["cheekPuff"] = vec(puff_l, (0.85, 0.0, 0.30)) + vec(puff_r, (-0.85, 0.0, 0.30))
    squint_l = skin_only(gauss(v, (3.4, 1.9, 8.6), (1.3, 0.75, 1.4)))
    squint_r = skin_only(gauss(v, (-3.4, 1.9, 8.6), (1.3, 0.75, 1.4)))
    shapes["cheekSquint_L"] = vec(squint_l, (0.0, 0.54, 0.18))
    shapes["cheekSquint_R"] = vec(squint_r, (0.0, 0.54, 0.18))
    sneer_l = skin_only(gauss(v, (1.15, -0.1, 10.9), (0.85, 1.0, 1.2)))
    sneer_r = skin_only(gauss(v, (-1.15, -0.1, 10.9), (0.85, 1.0, 1.2)))
    shapes["noseSneer_L"] = vec(sneer_l, (0.12, 0.80, 0.08))
    shapes["noseSneer_R"] = vec(sneer_r, (-0.12, 0.80, 0.08))

    brow_l = skin_only(gauss(v, (3.1, 5.9, 9.3), (1.7, 0.9, 1.6)))
    brow_r = skin_only(gauss(v, (-3.1, 5.9, 9.3), (1.7, 0.9, 1.6)))
    shapes["browDown_L"] = vec(brow_l, (-0.18, -0.52, 0.14))
    shapes["browDown_R"] = vec(brow_r, (0.18, -0.52, 0.14))
    inner = skin_only(
        gauss(v, (1.4, 5.9, 10.2), (0.9, 1.1, 1.3)) + gauss(v, (-1.4, 5.9, 10.2), (0.9, 1.1, 1.3))
    )
    shapes["browInnerUp"] = vec(inner, (0.0, 0.55, 0.02))
    outer_l = skin_only(gauss(v, (4.6, 5.8, 8.4), (1.1, 1.0, 1.3)))
    outer_r = skin_only(gauss(v, (-4.6, 5.8, 8.4), (1.1, 1.0, 1.3)))
    shapes["browOuterUp_L"] = vec(outer_l, (0.0, 0.76, 0.0))
    shapes["browOuterUp_R"] = vec(outer_r, (0.0, 0.76, 0.0))

    for side, tag in ((1.0, "L"), (-1.0, "R")):
        shapes[f"eyeBlink_{tag}"] = np.where(on_skin[:, None], _blink_delta(v, side), 0.0)
    return shapes
