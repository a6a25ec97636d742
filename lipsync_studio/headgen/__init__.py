"""Generate the bundled default head: our own procedural geometry, blendshapes and landmarks.

Run ``python -m lipsync_studio.headgen -o assets/heads/default_head.npz``. This is a build-time
tool: nothing the application runs imports it (an import-linter contract says so); it uses only
:mod:`lipsync_studio.core` and :mod:`lipsync_studio.data`.

The head is built in centimetres, +y up, looking down +z, the character's left at +x:

* **Style.** A clean, clay-like stylised bust: head, neck and shoulders are one surface, with a
  close cap of hair and soft brows. Proportions follow the usual anthropometric rules: the
  face in three equal thirds (hairline to brows, brows to nose base, nose base to chin), the
  eyes about an eye's width apart, the mouth about as wide as the inner edges of the irises,
  the ears from the brows' height down to the nose base's.
* **Skin.** An implicit solid (smooth union of ellipsoids for cranium, face, jaw, chin, cheeks,
  nose, brow ridge and the lids' own surface round each eye, a neck and a shoulder-and-chest
  block cut flat below) is ray-cast from a point behind the mouth along a latitude-longitude
  grid that is dense over the face and thins out where no camera looks closely (fewer rows
  behind the ears, under the hair and under the jaw, every second column over the neck, chest
  and crown, the strips zipped together without T-junctions); the bust's rows follow its flat
  bottom edge, so the edge is a clean line of the mesh. The mouth slit is the grid row at the
  level of the ray origin, cut open between the mouth corners so the two lips are separate
  surfaces. Lips are sculpted on top of the cast surface; the hair cap is raised off the
  cranium, and hair and brows are painted in steps of colour towards the skin's (the renderer
  blends them per vertex).
* **Eyes.** Eyeball spheres (sclera, iris and pupil as polar caps), their always hidden back
  closed onto the back pole. Around each eye the skin is laid on a lid ellipsoid in front of
  the eyeball, recessed behind it inside an almond-shaped fissure, so the lid margins are
  where skin and eyeball meet.
* **Mouth.** A dark mouth bag facing inward, upper and lower rows of teeth on an arch, gums and a
  tongue. The lower teeth, lower gums, tongue and the floor of the bag follow the jaw.
* **Ears** as flattened ellipsoids with a rolled rim round a hollow concha.

Blendshapes are smooth displacement fields with the names of section 3.2's 39-shape set in the
ARKit/ICT-FaceKit style (jawOpen, mouthSmile_L, ...). ``jawOpen`` rotates the lower face about a
hinge near the ears with a weight that is harmonic on the mesh (1 on the lower lip and chin, 0 on
the upper lip and skull), so the skin stretches smoothly round the mouth corners and the cheeks;
down the neck it falls off smoothly with the height below the floor under the jaw.
Every shared shape is at least 0.7 of ICT-FaceKit's at weight 1 (largest vertex displacement
over the inter-ocular distance), and no shape moves the lower lip's edge above the upper's
(mouthClose undoes jawOpen exactly, under it). The 68 landmark vertices follow the iBUG
68-point layout; the paper's 2-D key shapes (eq. 12-14) are their frontal projections.

The modules follow the build: :mod:`.anatomy` (names, measurements, materials),
:mod:`.geometry` (small helpers), :mod:`.skin_solid` (the implicit solid and the ray casting),
:mod:`.mesh` (mesh assembly and the skin grid), :mod:`.sculpt` (lips and eyes on the skin),
:mod:`.parts` (eyeballs, mouth interior, lip lining, ears), :mod:`.hair` (the cap and the
brows' density), :mod:`.fields` (smooth weight fields), :mod:`.blendshapes`, :mod:`.landmarks`
and :mod:`.build` (putting it together, and the command).
"""

from __future__ import annotations

from lipsync_studio.headgen.anatomy import BLENDSHAPE_NAMES
from lipsync_studio.headgen.build import build_default_head, main

__all__ = ["BLENDSHAPE_NAMES", "build_default_head", "main"]
