"""Smooth weight fields on the skin: harmonic interpolation on the mesh graph (the jaw weight:
1 on the lower lip and chin, 0 on the upper lip and skull) and the region masks the blendshapes
are shaped by."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from lipsync_studio.headgen.anatomy import MOUTH_HALF_WIDTH, MOUTH_Y
from lipsync_studio.headgen.geometry import smoothstep
from lipsync_studio.headgen.mesh import Skin
from lipsync_studio.headgen.sculpt import lower_vermilion, upper_vermilion
from lipsync_studio.headgen.skin_solid import adjacency, jaw_floor


def harmonic_field(n: int, tris: np.ndarray, values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Solve the graph Laplace equation: ``values`` where ``known``, harmonic elsewhere, (n,).

    Because the mouth slit is cut in the mesh, a field fixed to 1 on the lower lip and 0 on the
    upper lip flows round the mouth corners instead of jumping across the slit.
    """
    a = adjacency(n, tris)
    lap = sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a
    lap = lap.tocsr()
    free = np.nonzero(~known)[0]
    fixed = np.nonzero(known)[0]
    out = np.zeros(n)
    out[fixed] = values[fixed]
    if free.size:
        rhs = -lap[free][:, fixed] @ values[fixed]
        isolated = np.asarray(lap[free][:, free].diagonal()) == 0
        system = lap[free][:, free] + sp.diags(isolated.astype(np.float64))
        out[free] = spla.spsolve(system.tocsc(), rhs)
    return np.clip(out, 0.0, 1.0)


@dataclass
class Fields:
    jaw: np.ndarray
    upper_lip: np.ndarray
    lower_lip: np.ndarray
    upper_red: np.ndarray
    lower_red: np.ndarray


def skin_fields(skin: Skin) -> Fields:
    v = skin.vertices
    n = len(v)
    x, my, z = v[:, 0], v[:, 1] - MOUTH_Y, v[:, 2]
    lower = skin.lower_lip_side
    w = MOUTH_HALF_WIDTH
    in_span = np.abs(x) < w
    front = z > 7.0

    known = np.zeros(n, dtype=bool)
    val = np.zeros(n)
    # The jaw is held at 1 down to a little above the floor under it, and the neck at 0 from
    # 5 cm below that floor: the underside and the throat between are left free, so the weight
    # falls off smoothly down the neck (which stretches) rather than across a row or two of
    # the mesh (which creases).
    below_floor = jaw_floor(v)
    one = (lower & (np.abs(x) < 0.45 * w) & front & (my > -1.2)) | (
        (my < -2.2) & (z > 2.5) & (below_floor < -0.3) & (np.abs(x) < 5.2)
    )
    zero = (~lower & in_span & front) | (my > 1.6) | (below_floor > 5.0) | (z < -2.0)
    known |= one | zero
    val[one] = 1.0
    jaw = harmonic_field(n, skin.triangles, val, known)
    # Down the neck the weight is a smooth function of the height below the floor and of the
    # depth, not the graph's harmonic one: on the mesh's thin cells that one varies a little
    # from column to column, which the stretch under jawOpen shows as vertical streaks.
    neck = smoothstep(5.0, 0.0, below_floor) * smoothstep(-2.0, 2.5, z)
    jaw = jaw + (neck - jaw) * smoothstep(-0.3, 1.5, below_floor)

    def lip_field(own_side: np.ndarray, reach: float) -> np.ndarray:
        kn = np.zeros(n, dtype=bool)
        vv = np.zeros(n)
        dist = np.hypot(x / 1.25, my)
        on = own_side & (np.abs(x) < w - 0.15) & front & (np.abs(my) < 1.0)
        off = (~own_side & (np.abs(x) < w + 0.3) & front & (np.abs(my) < 1.5)) | (dist > reach) | (z < 5.0)
        kn |= on | off
        vv[on] = 1.0
        return harmonic_field(n, skin.triangles, vv, kn)

    # sculpting moved the slit a little off MOUTH_Y; a tolerance keeps it on its own lip
    upper_side = ~lower & (my >= -0.3)
    lower_side = lower & (my <= 0.3)
    upper_lip = lip_field(upper_side, 3.4)
    lower_lip = lip_field(lower_side, 3.4)
    hu, hl = upper_vermilion(x), lower_vermilion(x)
    upper_red = upper_lip * smoothstep(hu + 0.35, hu * 0.6, my) * upper_side
    lower_red = lower_lip * smoothstep(-hl - 0.35, -hl * 0.6, my) * lower_side
    return Fields(jaw, upper_lip, lower_lip, upper_red, lower_red)
