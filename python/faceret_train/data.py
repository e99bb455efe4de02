"""Training data: a character (rest mesh, 88 landmarks, pooling tables) and its animation
frames, picked by deformation, split 8:2 and standardised per vertex.

A rig file may hold several meshes (an avatar: head, teeth, eyes, body); the character is the
part `region.select_part` picks: the one named (`--source-part`/`--target-part`), else the mesh
that carries the morph targets. Landmark files hold the whole file's vertex indices.

Animations may be Live Link Face CSV files (ARKit curves applied to the rig's morph targets by
name, `names.rig_weights`), glTF/GLB files with morph-weight animations (every animation in the
file, bound to the rig by target name) or folders of OBJ frames (absolute positions, of the
whole rig file's vertices or of the character's).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .core.errors import FaceretError, file_error
from .core.fbx import glb_of_fbx
from .core.gltf import load_gltf
from .core.landmarks import LandmarkFile
from .core.livelink import load_livelink_csv
from .core.load import load_mesh
from .core.mesh import Mesh
from .core.names import rig_weights
from .core.objseq import load_obj_sequence
from .core.region import PartChoice, pieces, select_part
from .core.tables import PoolingTables


@dataclass
class Character:
    """A rest mesh (with its morph targets when it has them), its 88 landmarks and tables."""

    name: str
    mesh: Mesh
    landmarks: NDArray[np.int64]  # (88,)
    tables: PoolingTables
    rig_path: str = ""
    landmarks_path: str = ""
    # the rig file's vertex of each of mesh's (None: the character is the whole file), and
    # how many vertices the file has
    to_full: NDArray[np.int64] | None = None
    file_vertex_count: int = 0
    part_description: str = ""

    @property
    def vertex_count(self) -> int:
        return self.mesh.vertex_count

    @staticmethod
    def from_mesh(name: str, mesh: Mesh, landmarks: NDArray[np.int64]) -> Character:
        lm = np.asarray(landmarks, np.int64)
        tables = PoolingTables.compute(mesh.positions, mesh.edges(), lm)
        return Character(name=name, mesh=mesh, landmarks=lm, tables=tables)


def load_character(
    name: str,
    rig: str | Path,
    landmarks: str | Path,
    part: str | list[str] | None = None,
    option: str = "--part",
) -> Character:
    """The character in `rig`: the part `part` names, else the mesh with the morph targets
    (`region.select_part`; `option` is the flag the user would give to pick another). The
    landmark file's indices are the rig file's, mapped into the part."""
    full = load_mesh(rig)
    choice = select_part(full, part, rig, option)
    lm = landmarks_of(choice, landmarks)
    try:
        ch = Character.from_mesh(name, choice.mesh, lm)
    except FaceretError as e:
        raise FaceretError(f"{rig} with {landmarks}: {e}") from None
    ch.rig_path = str(rig)
    ch.landmarks_path = str(landmarks)
    ch.to_full = None if choice.region is None else choice.region.to_full
    ch.file_vertex_count = full.vertex_count
    ch.part_description = choice.description
    return ch


def landmarks_of(choice: PartChoice, landmarks: str | Path) -> NDArray[np.int64]:
    """The 88 landmarks, as vertices of `choice.mesh`, of a landmark file of the whole file."""
    file = LandmarkFile.load(landmarks)
    context = str(landmarks)
    mapped = LandmarkFile(
        indices=choice.to_part(file.indices, context),
        extra=None if file.extra is None else choice.to_part(file.extra, context),
        scheme=file.scheme,
    )
    return mapped.landmarks88(choice.mesh.positions, context)


def animation_frames(
    path: str | Path, rig: Mesh, part_of: tuple[NDArray[np.int64], int] | None = None
) -> NDArray[np.float32]:
    """Absolute vertex positions (F, V, 3) of an animation file played on `rig`. When `rig` is
    a part of its file, `part_of` is (the file's vertex of each of rig's, the file's vertex
    count), and OBJ frames may hold the whole file's vertices or the part's."""
    p = Path(path)
    if p.is_dir():
        _, anim = load_obj_sequence(p)
        assert anim.shapes is not None
        n = anim.shapes.shape[1]
        if part_of is not None and n != rig.vertex_count and n == part_of[1]:
            return np.ascontiguousarray(anim.shapes[:, part_of[0]], np.float32)
        if n != rig.vertex_count:
            whole = f" (its file {part_of[1]})" if part_of is not None else ""
            raise file_error(p, f"frames have {n} vertices, the rig has {rig.vertex_count}{whole}")
        return np.ascontiguousarray(anim.shapes, np.float32)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        anims = [load_livelink_csv(p)]
    elif suffix in (".glb", ".gltf", ".fbx"):
        anims = load_gltf(glb_of_fbx(p) if suffix == ".fbx" else p)[1]
        if not anims:
            raise file_error(p, "no morph-weight animation in the file")
    else:
        raise file_error(p, "unknown animation type (expected .csv, .glb, .gltf, .fbx or a folder)")
    if not rig.morph_names:
        raise file_error(p, "the rig has no morph targets to play these weights on")
    frames = []
    for anim in anims:
        assert anim.curve_names is not None and anim.weights is not None
        try:
            w = rig_weights(anim.curve_names, anim.weights, rig.morph_names)
        except FaceretError as e:
            raise file_error(p, str(e)) from None
        frames.append(rig.blend(w).astype(np.float32))
    return np.ascontiguousarray(np.concatenate(frames), np.float32)


#: The largest distance, relative to the mesh's size, between a file's mesh and a bundle's
#: character after the best similarity for them to count as the same mesh (as `faceret run`:
#: MAX_RELATIVE_RESIDUAL in crates/faceret/src/output/into.rs; a quantised copy of the avatar
#: fixture is 3e-4 off, another character or a reordered copy whole percents).
SAME_MESH_RESIDUAL = 1e-3


def placement(
    rest: NDArray[np.floating], positions: NDArray[np.floating]
) -> tuple[float, NDArray[np.float64], NDArray[np.float64], float]:
    """(s, Q, t, relative residual): `positions ≈ s Q rest + t` by least squares (Umeyama; Q
    orthogonal, a reflection allowed, as `Similarity::fit` in similarity.rs), and the largest
    remaining distance over the diagonal of `positions`' bounding box."""
    a = np.asarray(rest, np.float64)
    b = np.asarray(positions, np.float64)
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    xa, xb = a - ma, b - mb
    var = float((xa * xa).sum())
    if a.shape != b.shape or not var > 0:
        return 1.0, np.eye(3), np.zeros(3), float("inf")
    u, sig, vt = np.linalg.svd(xb.T @ xa)
    q = u @ vt
    s = float(sig.sum() / var)
    t = mb - s * q @ ma
    size = float(np.linalg.norm(b.max(axis=0) - b.min(axis=0)))
    worst = float(np.linalg.norm(s * a @ q.T + t - b, axis=1).max())
    return s, q, t, worst / size if size > 0 else worst


def rig_of(
    path: str | Path, character: Character, part: str | list[str] | None = None
) -> PartChoice:
    """The mesh of the rig file `path` that is the bundle's `character` (its A or B), picked
    as `faceret run` picks it (crates/faceret/src/workflow/part.rs): the part `part` names; else
    the whole file when it has the character's vertex count; else the mesh whose vertices are
    the character's (the count, and the shape up to a similarity); else the mesh with the morph
    targets (`region.select_part`), which must then have the count. A mesh that is the
    character up to a similarity other than the identity (the same face exported in metres) is
    carried into the character's space. `description` says what was picked."""
    return _rig_in(load_mesh(path), path, character, part)


def frames_of_part(
    path: str | Path,
    character: Character,
    rig: str | Path | None = None,
    part: str | list[str] | None = None,
) -> NDArray[np.float32]:
    """Frames (F, V, 3) of the bundle's `character` from the animation file `path` (a Live Link
    Face CSV, glTF weights or OBJ frames of the rig file's or the character's vertices) played
    on `rig`: the mesh of that file `rig_of` picks, or the character's own rest mesh when
    `rig` is None."""
    if rig is None:
        return animation_frames(path, character.mesh)
    full = load_mesh(rig)
    choice = _rig_in(full, rig, character, part)
    part_of = None if choice.region is None else (choice.region.to_full, full.vertex_count)
    return animation_frames(path, choice.mesh, part_of)


def _rig_in(
    full: Mesh, path: str | Path, character: Character, part: str | list[str] | None
) -> PartChoice:
    n = character.vertex_count
    if part:
        choice = select_part(full, part, path)
    elif full.vertex_count == n:
        choice = PartChoice(full, f"using all of {Path(path).name}", None, Path(path).name)
    else:
        choice = _same_mesh(full, character, path) or select_part(full, None, path)
    if choice.mesh.vertex_count != n:
        others = ", ".join(f"'{p.name}' ({p.vertices} vertices)" for p in pieces(full))
        raise file_error(
            Path(path),
            f"{choice.label} has {choice.mesh.vertex_count} vertices but the bundle's character "
            f"'{character.name}' has {n} (the file has {others})",
        )
    residual = placement(character.mesh.positions, choice.mesh.positions)[3]
    if residual > SAME_MESH_RESIDUAL:
        choice.description += (
            f" (but not the bundle's character in shape: a vertex is {100 * residual:.2f}% of "
            "the face's size off after the best similarity; another character, or its vertices "
            "in another order)"
        )
    return _in_space_of(choice, character)


def _same_mesh(full: Mesh, character: Character, path: str | Path) -> PartChoice | None:
    """The mesh of `full` that is `character` up to a similarity (the best fitting one)."""
    best: tuple[float, PartChoice] | None = None
    for piece in pieces(full):
        if piece.vertices != character.vertex_count:
            continue
        choice = select_part(full, piece.node or piece.name, path)
        if choice.mesh.vertex_count != character.vertex_count:
            continue
        residual = placement(character.mesh.positions, choice.mesh.positions)[3]
        if residual <= SAME_MESH_RESIDUAL and (best is None or residual < best[0]):
            choice.description = (
                f"using mesh '{piece.name}' ({choice.mesh.vertex_count:,} vertices) of "
                f"{Path(path).name}: its vertices are the bundle's character's"
            )
            best = (residual, choice)
    return None if best is None else best[1]


def _in_space_of(choice: PartChoice, character: Character) -> PartChoice:
    """`choice` carried into `character`'s space when it is the character placed otherwise."""
    s, q, t, residual = placement(character.mesh.positions, choice.mesh.positions)
    size = float(np.ptp(choice.mesh.positions, axis=0).max())
    # A similarity within the same-mesh tolerance is rounding (a quantised copy), not a move.
    tol = SAME_MESH_RESIDUAL
    moved = abs(s - 1) > tol or float(np.abs(q - np.eye(3)).max()) > tol
    moved = moved or float(np.linalg.norm(t)) > tol * max(size, 1e-30)
    if residual > tol or not moved:
        return choice
    m = choice.mesh
    back = (np.asarray(m.positions, np.float64) - t) @ q / s
    deltas = np.asarray(m.morph_deltas, np.float64) @ q / s
    choice.mesh = Mesh(
        positions=back.astype(np.float32),
        triangles=m.triangles,
        parts=m.parts,
        morph_names=list(m.morph_names),
        morph_deltas=deltas.astype(np.float32).reshape(m.morph_deltas.shape),
    )
    choice.description += f" (scaled by {s:.6g}, turned and moved: carried into the bundle's space)"
    return choice


def deformation(frames: NDArray[np.float32], rest: NDArray[np.float32]) -> NDArray[np.float64]:
    """Per frame: the mean distance of the vertices from the rest shape."""
    d = frames.astype(np.float64) - rest.astype(np.float64)[None]
    return np.sqrt((d * d).sum(axis=2)).mean(axis=1)


def pick_frames(
    frames: NDArray[np.float32], rest: NDArray[np.float32], count: int | None
) -> NDArray[np.int64]:
    """Indices (ascending) of the `count` frames that deform most (all when None or more)."""
    n = frames.shape[0]
    if count is None or count >= n:
        return np.arange(n, dtype=np.int64)
    if count < 2:
        raise FaceretError(f"frames: need at least 2 training frames, asked for {count}")
    d = deformation(frames, rest)
    order = np.argsort(-d, kind="stable")  # largest first, ties by frame order
    return np.sort(order[:count]).astype(np.int64)


def split_frames(
    indices: NDArray[np.int64], test_fraction: float, seed: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """A seeded random split (train, test), both ascending; at least one frame in each."""
    n = indices.size
    if n < 2:
        raise FaceretError(f"frames: {n} frame(s) cannot be split into training and test")
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    n_test = min(max(1, int(round(n * test_fraction))), n - 1)
    test = np.sort(indices[perm[:n_test]])
    train = np.sort(indices[perm[n_test:]])
    return train, test


@dataclass
class Standardisation:
    """x_std = (x - mean) / std, per vertex and coordinate, from the training frames; std is
    floored at `floor_rel` × its mean over all vertices (still vertices stay finite)."""

    mean: NDArray[np.float32]  # (V, 3)
    std: NDArray[np.float32]  # (V, 3)
    floor_rel: float
    floor: float

    @staticmethod
    def fit(train: NDArray[np.float32], floor_rel: float) -> Standardisation:
        x = train.astype(np.float64)
        mean = x.mean(axis=0)
        std = x.std(axis=0)
        level = float(std.mean())
        if not level > 0:
            raise FaceretError("training frames: the character never moves (zero variance)")
        floor = floor_rel * level
        return Standardisation(
            mean=mean.astype(np.float32),
            std=np.maximum(std, floor).astype(np.float32),
            floor_rel=floor_rel,
            floor=floor,
        )

    def apply(self, frames: NDArray[np.float32]) -> NDArray[np.float32]:
        return ((frames - self.mean[None]) / self.std[None]).astype(np.float32)

    def summary(self, rest: NDArray[np.float32]) -> dict[str, float]:
        return {
            "std_floor_relative": self.floor_rel,
            "std_floor": self.floor,
            "std_mean": float(self.std.mean()),
            "std_max": float(self.std.max()),
            "mean_offset_from_rest": float(np.linalg.norm(self.mean - rest, axis=1).mean()),
        }


@dataclass
class CharacterData:
    """A character's frames: all of them, the picked training/test split, standardised."""

    character: Character
    anim_paths: list[str]
    frames: NDArray[np.float32]  # (F, V, 3) every frame of every animation
    train_idx: NDArray[np.int64]
    test_idx: NDArray[np.int64]
    norm: Standardisation
    anim_frame_counts: list[int] = field(default_factory=list)

    @property
    def train(self) -> NDArray[np.float32]:
        return self.frames[self.train_idx]

    @property
    def test(self) -> NDArray[np.float32]:
        return self.frames[self.test_idx]

    def fingerprint(self) -> str:
        """A hash of the frames and the rest mesh: resuming on other data is refused."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.character.mesh.positions).tobytes())
        h.update(np.ascontiguousarray(self.character.landmarks).tobytes())
        h.update(np.ascontiguousarray(self.frames).tobytes())
        return h.hexdigest()[:16]

    def describe(self) -> dict[str, object]:
        return {
            "rig": self.character.rig_path,
            "landmarks": self.character.landmarks_path,
            "animations": [
                {"file": p, "frames": n}
                for p, n in zip(self.anim_paths, self.anim_frame_counts, strict=True)
            ],
            "frames_total": int(self.frames.shape[0]),
            "frames_train": int(self.train_idx.size),
            "frames_test": int(self.test_idx.size),
            "fingerprint": self.fingerprint(),
        }


def prepare_character(
    character: Character,
    anim_paths: list[str | Path],
    *,
    frame_count: int | None,
    test_fraction: float,
    std_floor_rel: float,
    seed: int,
) -> CharacterData:
    """Load every animation on the character's rig, pick and split the frames, standardise."""
    if not anim_paths:
        raise FaceretError(f"character '{character.name}': no animation given")
    part_of = None
    if character.to_full is not None:
        part_of = (character.to_full, character.file_vertex_count)
    chunks = [animation_frames(p, character.mesh, part_of) for p in anim_paths]
    frames = np.concatenate(chunks)
    try:
        picked = pick_frames(frames, character.mesh.positions, frame_count)
        train, test = split_frames(picked, test_fraction, seed)
        norm = Standardisation.fit(frames[train], std_floor_rel)
    except FaceretError as e:  # name the files the frames came from
        files = ", ".join(str(p) for p in anim_paths)
        raise FaceretError(f"{files} (character '{character.name}'): {e}") from None
    return CharacterData(
        character=character,
        anim_paths=[str(p) for p in anim_paths],
        frames=frames,
        train_idx=train,
        test_idx=test,
        norm=norm,
        anim_frame_counts=[int(c.shape[0]) for c in chunks],
    )
