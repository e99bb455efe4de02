"""A procedural demo pair of face-like characters with the same blendshapes on different meshes.

Source "A" is a regular triangulated grid mapped onto a face-shaped domain; target "B" is a
jittered polar (ring) triangulation with a different resolution. Both are smooth height-field
masks (forehead, brow ridge, eye sockets, nose, cheeks, lips with a mouth slit, chin) built
from one parametric face with per-character parameters (B is wider, has a longer chin, a bigger
nose, fuller lips). Units are centimetres, +Y up, +Z toward the viewer; the subject's left
(ICT `_L`, ARKit `...Left`) is +X.

Every blendshape is a displacement field defined relative to the facial features in shared
canonical face coordinates (u, v) ∈ unit disk (u across the face, v from chin -1 to top +1)
and scaled to each character, so the same weights make the same expression on both: that is
the ground truth of the pair. Landmarks are the 68 ibug points, placed in canonical
coordinates and snapped to distinct vertices.

`python -m faceret_train.demo --out models/demo [--preview docs/demo_pair.png]` writes:
source_rig.glb, source_anim.glb, source_landmarks.json, source_test_anim.glb, target_rig.glb,
target_anim.glb, target_landmarks.json, target_test_gt.glb (B driven by the test weights).
Everything is deterministic, byte for byte.

The package by concern: `params` (names, frame rate, both shapes), `fields` (smooth fields on
the canonical face), `geometry` (surface, triangulations, mouth slit), `blendshapes`,
`landmarks`, `build` (a character from those), `performance` (the scripted animations),
`files` (writing the pair) and `preview` (its picture).
"""

from .blendshapes import blendshape_deltas
from .build import build_character, character_on
from .files import generate_demo
from .geometry import DemoCharacter, grid_mesh, jaw_weight, ring_mesh, surface
from .landmarks import landmark_targets, snap_landmarks
from .params import BLENDSHAPES, FPS, REST_LIP_GAP, SOURCE, TARGET, FaceParams
from .performance import performance
from .preview import render_preview

__all__ = [
    "BLENDSHAPES",
    "FPS",
    "REST_LIP_GAP",
    "SOURCE",
    "TARGET",
    "DemoCharacter",
    "FaceParams",
    "blendshape_deltas",
    "build_character",
    "character_on",
    "generate_demo",
    "grid_mesh",
    "jaw_weight",
    "landmark_targets",
    "performance",
    "render_preview",
    "ring_mesh",
    "snap_landmarks",
    "surface",
]
