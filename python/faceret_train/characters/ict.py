"""Characters with ground truth from the ICT-FaceKit face model (`faceret-train make-ict`).

A character is `neutral + Σ c_i identity_modes[i]` (c_i ~ N(0, 1) from a seed, or given), cut
to the narrow (first 6706 vertices) or full (9409) face area, optionally stylised by a smooth
space warp (`stylise.py`) and re-meshed to a vertex count (`remesh.py`), with the 53 ICT
expression modes as its morph targets. The model is linear and its expression modes do not
depend on identity, so the same blendshape weights on two characters are a true pair.

Written as `NAME.glb` (rest mesh + 53 named morph targets, in the model's centimetres, +Y up,
+Z forward) and `NAME_landmarks.json` (the 68 ibug landmarks). Deterministic: the same
arguments give the same bytes.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.atomic import write_bytes_atomic
from ..core.errors import FaceretError
from ..core.gltf_write import write_glb
from ..core.landmarks import LandmarkFile
from ..core.mesh import Mesh
from ..core.names import bind_curves
from .expression_style import apply_expression_style
from .floating_pieces import add_floating_pieces
from .remesh import boundary_loops, decimate, edge_stretch, nearest_distinct
from .stylise import stylise

AREAS = ("narrow", "full")
FULL_FACE_VERTICES = 9409
NARROW_FACE_VERTICES = 6706
# poses whose edge stretch is reported: name → the morph targets set to 1
STRETCH_POSES: dict[str, tuple[str, ...]] = {
    "jawOpen": ("jawOpen",),
    "eyeBlink": ("eyeBlink_L", "eyeBlink_R"),
}


@dataclass(frozen=True)
class CharacterSpec:
    """How to build one character. `identity` (explicit coefficients, the rest 0) wins over
    `identity_seed`; neither means the generic neutral face. `stylise` is a list of
    (preset, amount); `vertices` re-meshes to that count; `seed` jitters the re-mesh."""

    identity_seed: int | None = None
    identity: tuple[float, ...] | None = None
    area: str = "narrow"
    stylise: tuple[tuple[str, float], ...] = ()
    vertices: int | None = None
    seed: int | None = None
    # per-shape amplitude and mixing changes (expression_style.py), applied before the warp
    expression_style: tuple[tuple[str, float], ...] = ()
    # separate brow and eye-line strips inside the face mesh (floating_pieces.py)
    floating_pieces: bool = False


@dataclass
class IctCharacter:
    """A built character; `stretch` / `dense_stretch`: per `STRETCH_POSES` pose, (max edge
    length ratio, max elongation in cm) on this mesh / on the mesh before re-meshing."""

    mesh: Mesh  # rest + 53 morph targets
    landmarks: NDArray[np.int64]  # (68,) ibug vertex indices
    source_vertices: NDArray[np.int64]  # each vertex's index in the ICT face
    coefficients: NDArray[np.float64]  # identity coefficients used
    spec: CharacterSpec
    stretch: dict[str, tuple[float, float]] = field(default_factory=dict)
    dense_stretch: dict[str, tuple[float, float]] = field(default_factory=dict)


# the benchmark pair (issue 3) and the easy identity swap pair: (name, spec)
BENCHMARK_STYLE: tuple[tuple[str, float], ...] = (
    ("wide-mouth", 0.2),
    ("big-eyes", 0.15),
    ("long-chin", 0.2),
)
STRONG_STYLE: tuple[tuple[str, float], ...] = (
    ("wide-mouth", 0.4),
    ("big-eyes", 0.3),
    ("long-chin", 0.35),
)
ALL_EXPRESSION_STYLES: tuple[tuple[str, float], ...] = (
    ("wide-jaw", 1.0),
    ("high-smile", 1.0),
    ("strong-blink", 1.0),
    ("big-brows", 1.0),
)
PAIRS: dict[str, tuple[tuple[str, CharacterSpec], tuple[str, CharacterSpec]]] = {
    "benchmark": (
        ("benchmark_a", CharacterSpec(identity_seed=1, area="narrow", vertices=3264)),
        (
            "benchmark_b",
            CharacterSpec(identity_seed=2, area="narrow", stylise=BENCHMARK_STYLE, vertices=3165),
        ),
    ),
    "easy": (
        ("easy_a", CharacterSpec(identity_seed=1, area="narrow")),
        ("easy_b", CharacterSpec(identity_seed=2, area="narrow")),
    ),
    # B moves in its own way (every expression-style preset), is strongly stylised, of another
    # identity, face area and vertex count: no warp of A's shapes reaches it
    "style": (
        ("style_a", CharacterSpec(identity_seed=11, area="narrow", vertices=3000, seed=3)),
        (
            "style_b",
            CharacterSpec(
                identity_seed=12,
                area="full",
                stylise=STRONG_STYLE,
                expression_style=ALL_EXPRESSION_STYLES,
                vertices=4200,
                seed=4,
            ),
        ),
    ),
    # B's face mesh holds floating brow strips and eye lines (not connected to the landmarks)
    "floating": (
        ("floating_a", CharacterSpec(identity_seed=1, area="narrow", vertices=3264)),
        (
            "floating_b",
            CharacterSpec(
                identity_seed=4,
                area="narrow",
                stylise=(("wide-mouth", 0.15), ("big-eyes", 0.25)),
                expression_style=(("high-smile", 0.5), ("big-brows", 1.0)),
                vertices=2800,
                seed=6,
                floating_pieces=True,
            ),
        ),
    ),
    # held out: never tuned on, measured at the end (other identities, areas, amounts)
    "heldout": (
        ("heldout_a", CharacterSpec(identity_seed=31, area="full", vertices=5000, seed=7)),
        (
            "heldout_b",
            CharacterSpec(
                identity_seed=32,
                area="narrow",
                stylise=(("big-eyes", 0.4), ("long-chin", 0.2), ("wide-mouth", 0.3)),
                expression_style=(("wide-jaw", 0.7), ("strong-blink", 1.0), ("high-smile", 0.8)),
                vertices=3500,
                seed=8,
                floating_pieces=True,
            ),
        ),
    ),
}


def _require(arrays: dict[str, NDArray[Any]], source: str) -> None:
    need = (
        "neutral",
        "triangles",
        "identity_modes",
        "expression_names",
        "expression_modes",
        "landmarks68",
    )
    missing = [k for k in need if k not in arrays]
    if missing:
        raise FaceretError(f"{source}: lacks {', '.join(missing)} (not an ICT face npz?)")
    v = arrays["neutral"].shape[0]
    if v < FULL_FACE_VERTICES:
        raise FaceretError(f"{source}: 'neutral' has {v} vertices, the ICT face has 9409")
    for key in ("identity_modes", "expression_modes"):
        a = arrays[key]
        if a.ndim != 3 or a.shape[1:] != (v, 3):
            raise FaceretError(f"{source}: '{key}' is {a.shape}, expected (N, {v}, 3)")
    if arrays["expression_names"].shape[0] != arrays["expression_modes"].shape[0]:
        raise FaceretError(f"{source}: expression_names and expression_modes differ in count")
    if arrays["landmarks68"].shape != (68,):
        raise FaceretError(f"{source}: 'landmarks68' is {arrays['landmarks68'].shape}, not (68,)")


def identity_coefficients(spec: CharacterSpec, mode_count: int) -> NDArray[np.float64]:
    """The identity coefficients of `spec`: explicit (zero-padded), N(0, 1) from the seed, or 0."""
    c = np.zeros(mode_count)
    if spec.identity is not None:
        given = np.asarray(spec.identity, np.float64)
        if given.size > mode_count:
            raise FaceretError(
                f"--identity: {given.size} coefficients, the model has {mode_count} modes"
            )
        if not np.isfinite(given).all():
            raise FaceretError("--identity: the coefficients must be finite numbers")
        c[: given.size] = given
    elif spec.identity_seed is not None:
        c = np.random.default_rng(spec.identity_seed).standard_normal(mode_count)
    return c


def area_vertices(arrays: dict[str, NDArray[Any]], area: str) -> int:
    if area == "narrow":
        return int(arrays.get("narrow_face_vertices", NARROW_FACE_VERTICES))
    if area == "full":
        return FULL_FACE_VERTICES
    raise FaceretError(f"--area: '{area}' is not one of {', '.join(AREAS)}")


def pose_deltas(mesh: Mesh, targets: tuple[str, ...]) -> NDArray[np.float64]:
    """Sum of the named morph targets (each at weight 1)."""
    out = np.zeros((mesh.vertex_count, 3))
    for name in targets:
        if name not in mesh.morph_names:
            raise FaceretError(f"the rig has no morph target '{name}'")
        out += mesh.morph_deltas[mesh.morph_names.index(name)]
    return out


def stretch_of(
    rest: NDArray[np.floating],
    triangles: NDArray[np.integer],
    names: list[str],
    deltas: NDArray[np.floating],
) -> dict[str, tuple[float, float]]:
    """Per `STRETCH_POSES` pose: (max edge length ratio, max elongation in cm)."""
    out: dict[str, tuple[float, float]] = {}
    for pose, targets in STRETCH_POSES.items():
        d = np.zeros_like(np.asarray(rest, np.float64))
        for t in targets:
            d += deltas[names.index(t)]
        out[pose] = edge_stretch(rest, np.asarray(rest, np.float64) + d, triangles)
    return out


def build_character(
    arrays: dict[str, NDArray[Any]],
    spec: CharacterSpec,
    *,
    source: str = "ict_face.npz",
    progress: bool = False,
) -> IctCharacter:
    """Build the character `spec` describes from the packed ICT arrays (`ict.load_packed`)."""
    _require(arrays, source)
    n = area_vertices(arrays, spec.area)
    tris_all = np.asarray(arrays["triangles"], np.int64)
    tris = tris_all[(tris_all < n).all(axis=1)]
    landmarks = np.asarray(arrays["landmarks68"], np.int64)
    if landmarks.min() < 0 or landmarks.max() >= n:
        raise FaceretError(f"{source}: a landmark lies outside the {spec.area} face area")
    modes = np.asarray(arrays["identity_modes"])
    coefficients = identity_coefficients(spec, modes.shape[0])
    rest = np.asarray(arrays["neutral"][:n], np.float64)
    if modes.shape[0]:
        rest = rest + np.tensordot(coefficients, modes[:, :n].astype(np.float64), axes=1)
    deltas = np.asarray(arrays["expression_modes"][:, :n], np.float64)
    names = [str(x) for x in arrays["expression_names"]]
    if spec.expression_style:
        deltas = apply_expression_style(deltas, names, list(spec.expression_style))
    if spec.stylise:
        rest, deltas = stylise(rest, deltas, landmarks, list(spec.stylise))
    dense = stretch_of(rest, tris, names, deltas)
    source_vertices = np.arange(n, dtype=np.int64)
    if spec.vertices is not None and spec.vertices != n:
        if spec.vertices > n:
            raise FaceretError(
                f"--vertices: {spec.vertices} is more than the {spec.area} face's {n} vertices "
                "(re-meshing only decimates)"
            )
        poses = np.concatenate([rest[None], rest[None] + deltas])
        dec = decimate(
            poses, tris, spec.vertices, protected=landmarks, seed=spec.seed, progress=progress
        )
        old_landmark_positions = rest[landmarks]
        source_vertices = dec.kept
        rest = rest[dec.kept]
        deltas = deltas[:, dec.kept]
        tris = dec.triangles
        landmarks = nearest_distinct(old_landmark_positions, rest)
    if spec.floating_pieces:
        rest, tris, deltas, copies = add_floating_pieces(rest, tris, deltas, landmarks)
        source_vertices = np.concatenate([source_vertices, source_vertices[copies]])
    mesh = Mesh(
        positions=rest.astype(np.float32),
        triangles=tris.astype(np.int64),
        morph_names=names,
        morph_deltas=deltas.astype(np.float32),
    )
    mesh.validate(f"character from {source}")
    return IctCharacter(
        mesh=mesh,
        landmarks=landmarks.astype(np.int64),
        source_vertices=source_vertices,
        coefficients=coefficients,
        spec=spec,
        stretch=stretch_of(mesh.positions, mesh.triangles, names, mesh.morph_deltas),
        dense_stretch=dense,
    )


def output_paths(out: str | Path) -> tuple[Path, Path]:
    """`DIR/NAME` (or `DIR/NAME.glb`) → (DIR/NAME.glb, DIR/NAME_landmarks.json)."""
    p = Path(out)
    if p.suffix.lower() == ".glb":
        p = p.with_suffix("")
    if not p.name:
        raise FaceretError(f"{out}: --out must be DIR/NAME")
    return p.with_name(p.name + ".glb"), p.with_name(p.name + "_landmarks.json")


def write_character(character: IctCharacter, out: str | Path) -> tuple[Path, Path]:
    """Write `out.glb` and `out_landmarks.json` atomically; return their paths."""
    glb, lm = output_paths(out)
    deltas = character.mesh.morph_deltas
    moved = int(np.any(deltas != 0, axis=2).sum())
    sparse = moved * 16 < 0.8 * deltas.shape[0] * deltas.shape[1] * 12  # only where it saves
    write_glb(glb, character.mesh, name=glb.stem, sparse_targets=sparse)
    LandmarkFile(indices=[int(i) for i in character.landmarks]).save(lm)
    return glb, lm


def livelink_unbound(morph_names: list[str], curve_names: list[str]) -> list[str]:
    """The Live Link Face (ARKit) curves that drive no morph target of the rig."""
    bound = {c for c, _ in bind_curves(curve_names, morph_names)}
    return [name for i, name in enumerate(curve_names) if i not in bound]


def _draw(ax: Any, positions: NDArray[np.floating], triangles: NDArray[np.integer]) -> None:
    """Front view (orthographic along −Z), painter's order, Lambert grey with thin edges."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    p = np.asarray(positions, np.float64)
    t = np.asarray(triangles, np.int64)
    n = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    light = np.array([0.3, 0.4, 1.0]) / np.linalg.norm([0.3, 0.4, 1.0])
    shade = 0.25 + 0.7 * np.clip(n @ light, 0.0, 1.0)
    front = np.flatnonzero(n[:, 2] > -0.05)
    order = front[np.argsort(p[t[front]].mean(axis=1)[:, 2], kind="stable")]
    ax.add_collection(
        PolyCollection(
            p[t[order]][:, :, :2],
            facecolors=plt.cm.gray(shade[order]),
            edgecolors=(0.0, 0.0, 0.0, 0.35),
            linewidths=0.25,
        )
    )
    ax.set_aspect("equal")
    ax.axis("off")


def render_character(character: IctCharacter, path: str | Path, title: str = "") -> None:
    """A PNG of the rig: rest, jawOpen = 1, eyeBlink = 1, and close-ups of the open mouth and
    the closed eye, with the 68 landmarks on the rest shape."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mesh = character.mesh
    rest = np.asarray(mesh.positions, np.float64)
    jaw = rest + pose_deltas(mesh, STRETCH_POSES["jawOpen"])
    blink = rest + pose_deltas(mesh, STRETCH_POSES["eyeBlink"])
    lm = rest[character.landmarks]
    fig, axes = plt.subplots(1, 5, figsize=(22, 6), gridspec_kw={"width_ratios": [1, 1, 1, 1, 1]})
    panels = [
        ("rest + landmarks", rest, None),
        ("jawOpen = 1", jaw, None),
        ("eyeBlink_L/R = 1", blink, None),
        ("jawOpen = 1 (mouth)", jaw, (lm[48], lm[54], lm[8])),
        ("eyeBlink = 1 (left eye)", blink, (lm[42], lm[45], lm[44])),
    ]
    for ax, (label, pose, focus) in zip(axes, panels, strict=True):
        _draw(ax, pose, mesh.triangles)
        lo = pose[:, :2].min(axis=0)
        hi = pose[:, :2].max(axis=0)
        if focus is not None:
            pts = np.array(focus)[:, :2]
            centre = pts.mean(axis=0)
            half = 0.75 * float(np.ptp(pts, axis=0).max())
            lo, hi = centre - half, centre + half
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_title(label)
    axes[0].scatter(lm[:, 0], lm[:, 1], s=6, c="tab:red", zorder=5)
    s = character.stretch
    fig.suptitle(
        f"{title} {mesh.vertex_count} vertices, {mesh.triangle_count} triangles; max edge "
        f"stretch jawOpen ×{s['jawOpen'][0]:.1f} (+{s['jawOpen'][1]:.2f} cm), eyeBlink "
        f"×{s['eyeBlink'][0]:.1f} (+{s['eyeBlink'][1]:.2f} cm)"
    )
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=70)
    plt.close(fig)
    write_bytes_atomic(Path(path), buffer.getvalue())


def describe(name: str, character: IctCharacter) -> str:
    m = character.mesh
    loops = boundary_loops(m.triangles, m.vertex_count)
    parts = [
        f"{name}: {m.vertex_count} vertices, {m.triangle_count} triangles, "
        f"{len(m.morph_names)} morph targets, boundary loops {[len(x) for x in loops]}"
    ]
    for pose, (ratio, elong) in character.stretch.items():
        d_ratio, d_elong = character.dense_stretch[pose]
        parts.append(
            f"  {pose} = 1: max edge stretch ×{ratio:.2f}, max elongation {elong:.3f} cm "
            f"(dense mesh ×{d_ratio:.2f}, {d_elong:.3f} cm)"
        )
    return "\n".join(parts)


def parse_identity(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise FaceretError(
            f"--identity: '{text}' is not a comma-separated list of numbers"
        ) from None
    if not values:
        raise FaceretError("--identity: no coefficients")
    return values


__all__ = [
    "AREAS",
    "BENCHMARK_STYLE",
    "PAIRS",
    "STRETCH_POSES",
    "IctCharacter",
    "CharacterSpec",
    "build_character",
    "describe",
    "identity_coefficients",
    "livelink_unbound",
    "output_paths",
    "parse_identity",
    "pose_deltas",
    "render_character",
    "stretch_of",
    "write_character",
]
