"""The built-in synthetic speaker: a smooth face whose lips roll into the mouth, with exact truth.

Frame: the scanner axis is the y axis through the origin (``direction`` (0, 1, 0)), the face
looks toward +z (``front`` (0, 0, 1)), x is the speaker's left; θ = atan2(x, z), z_cyl = y.
The mouth centre (between the lips) is at y = 0.  Units: mm.

Geometry (all in the cylindrical half-plane of one θ, coordinates (ρ, h) = (distance from the
axis, height)):

* The face is a smooth height field ρ = r_face(θ, h): a rounded head of radius
  ``head_radius_mm`` with Gaussian nose, chin, cheeks, brow and eye sockets, and a skin roll that
  rises toward the vermilion border (half of the lip protrusion).
* Each lip section (upper and lower, for every θ between the mouth corners) runs from the outer
  contour O (vermilion border, on the face) forward over the lip to the lip margin M (the point
  nearest the opening: what a scanner sees as the inner contour), then back into the mouth and
  down (lower lip) / up (upper lip) to the deepest point E, ``inner_depth_mm`` behind O.  The
  curve family is NOT a B-spline: O → front → M → back is a superellipse |Δρ/a|^n + |Δh/b|^n = 1
  (exponent ``upper_exponent`` / ``lower_exponent`` in [2, 5], non-integer by default; semi-axes
  differ per quadrant, the curve stays C¹) centred on the margin's ρ, and back → E is a quarter ellipse that leaves
  the superellipse tangentially.  Upper and lower margins share their ρ, so closed lips touch.
* Behind the lips is the mouth cavity: a floor from E(lower) inward, a back wall about
  ``inner_depth_mm + 20`` mm behind the lips, a ceiling back to E(upper).  Rays through the
  opening hit the back wall.  Toward the corners every size tapers to zero, so both outer
  contours meet at the same point.

The whole surface is one structured grid (θ columns × a simple polyline per column: face below,
lower lip, cavity, upper lip, face above), so triangles are consistently oriented (normals toward
the air) and the lips never cross (the lower lip stays below its margin, the upper above its
own); the lips' and cavity's rows collapse to one point per column outside the mouth.

Mouth shape along the mouth (normalised position x = 0 at the speaker's right corner (−x, smaller
θ) to 1 at the left corner): mouth line h0 = corner_lift·(2x − 1)²; opening
g = opening·sin(πx')^0.7 between the inner corners (x' = (x − inset)/(1 − 2·inset)); margins
h0 ± g/2; upper border = upper margin + sin(πx)^0.8·(upper height + Cupid's bow), bow =
bow_depth·(1 − exp(−((x − ½)/0.075)²)); lower border = lower margin − sin(πx)^0.7·lower height.

Articulation (:class:`Articulation`; the speaker's own posture is :meth:`Articulation.from_params`):
with τ = sin(πx')^0.7 as above, the lower margin is h0 − (jaw − press/2)·τ and the upper margin
h0 − (jaw − press/2)·τ + opening·τ, press = max(−opening, 0): a negative opening makes the margins
cross (pressed lips interpenetrate by |opening|, both lips pushed |opening|/2 past the line at
jaw 0).  ``spread`` scales the mouth width by (1 + spread), lifts the corners by 8·spread mm and
thins the lips (heights × (1 − 0.6·spread)); ``protrusion_mm`` pushes the lip borders (and with
them the margins and the outer lip) forward by protrusion·exp(−½(θ/0.9α)²) (α: the corner
angle; flat over the height of the lips at the middle, the skin above and below following with a
7 mm Gaussian), makes the lips 4 %/mm taller and their tips 0.3 mm/mm more prominent, while the
back wall and the deepest inner lip points stay; ``jaw_mm`` beyond the speaker's own
(opening_mm / 2) moves the chin (the face below the mouth line, fading out toward the neck and
the ears) down.  The mesh topology (vertex count, triangles, contour vertex paths) is the same for
every articulation of a speaker: :func:`synth_face` gives the face of any articulation,
:func:`synth_postures` a posture set, :func:`syllable_track` a b/m/p syllable sequence.

Parts: :mod:`.params` (speaker and articulation parameters, constants), :mod:`.mouth` (the
analytic mouth geometry), :mod:`.texture`, :mod:`.topology` (the fixed mesh grid and contour
paths), :mod:`.speaker` (building, writing and scanning a speaker), :mod:`.postures` (posture
sampling) and :mod:`.syllables` (syllable timing).
"""
from __future__ import annotations

from .params import ARTICULATION_NAMES, Articulation, SpeakerParams
from .speaker import SynthSpeaker, default_scan_settings, make_speaker, write_speaker
from .postures import articulation_faces, synth_face, synth_postures
from .syllables import syllable_track

__all__ = ["SpeakerParams", "Articulation", "ARTICULATION_NAMES", "SynthSpeaker", "default_scan_settings", "make_speaker", "write_speaker", "synth_face", "articulation_faces", "synth_postures", "syllable_track"]
