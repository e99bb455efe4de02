"""Landmarks placed for you: the 68 ibug landmarks on a new face, with no clicks.

A small template face with known landmarks (`templates/ict_face_template.npz`, the ICT-FaceKit
neutral's narrow face decimated, `make_template`) is registered onto the mesh and each template
landmark is snapped to the nearest suitable vertex of the mesh:

1. orientation: the file's axes turned into faceret's convention (+Y up, +Z forward, glTF's;
   `up`/`forward` override it); the 24 axis-aligned turns are tried coarsely and a clearly
   better one is reported (and used unless the caller fixed the axes);
2. the surface: vertices welded by position (UV seams split them in glTF files), components
   smaller than a tenth of the largest one by area dropped (eyeballs, teeth, brow strips and
   eye lines floating in front of the skin), the optional part kept;
3. a rough similarity: scale from the widths of the front-facing parts, the nose tips (the most
   forward points) put together, then several starts of a symmetric, truncated similarity ICP,
   the best kept;
4. non-rigid ICP (Amberg, Romdhani & Vetter 2007, optimal-step NICP: an affine transform per
   template vertex, stiffness decreasing), correspondences point-to-plane, both ways (template
   → mesh and mesh → template, which moves features onto features), rejected by distance,
   normal angle and on the mesh's boundary, so a full head against the face-only template,
   open or closed slits and floating pieces do not pull it; the template's mouth and eye slits
   are drawn onto the mesh's open slits, corner to corner, in the front view;
5. each deformed template landmark snapped, in ibug order, to the nearest vertex not taken whose
   normal agrees; an upper lip or lid landmark never to a vertex on the lower side of an open
   slit of the mesh, a lower one never to the upper side (`slit_sides`).

The quality figures: the registration's mean residual (relative to the face size, the outer eye
corners' distance), the share of template vertices that found the mesh, and how far the
template had to bend away from a similarity (`bend_of`: a non-face takes the template's shape
only by bending it far).

By concern: `template`, `geometry`, `surface`, `slits`, `register` (steps 3 and 4), `place`
(steps 1 and 5, `place_landmarks`) and `files` (the landmark file, its picture, `fit`'s
landmarks placed for you).
"""

from .files import landmark_picture, landmarks_for_fit, picture_path_for, write_placement
from .geometry import axis_rotation
from .place import Placement, landmark_file, place_landmarks, snap_landmarks
from .register import coarse_align, nicp
from .slits import slit_sides
from .surface import Surface, build_surface, select_part
from .template import DEFAULT_TEMPLATE, TEMPLATE_DIR, TEMPLATE_VERTICES, Template, make_template

__all__ = [
    "DEFAULT_TEMPLATE",
    "Placement",
    "Surface",
    "TEMPLATE_DIR",
    "TEMPLATE_VERTICES",
    "Template",
    "axis_rotation",
    "build_surface",
    "coarse_align",
    "landmark_file",
    "landmark_picture",
    "landmarks_for_fit",
    "make_template",
    "nicp",
    "picture_path_for",
    "place_landmarks",
    "select_part",
    "slit_sides",
    "snap_landmarks",
    "write_placement",
]
