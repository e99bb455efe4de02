"""glTF 2.0 reader (.gltf with external/data-URI buffers, .glb), numpy + json (mirrors
crates/faceret/src/io/gltf.rs, choice for choice; the bytes behind the document — container,
buffers, meshopt views, accessors, the budget — are `gltf_data.py`, as gltf_data.rs).

The default scene's node tree (or the first scene, or every root node when there are no scenes)
is walked depth-first, parents first, each node once. Every node with a mesh contributes its
TRIANGLES primitives that have POSITION (strips and fans converted as the spec defines them,
degenerate triangles kept; points and lines skipped), positions placed by the node's world
transform or, for a skinned mesh, by the bind pose of the joint that carries most of the
primitive's weight (joint world · inverse bind matrix; skinning itself is not evaluated); index
order is kept even under a mirroring transform. Each primitive becomes one `Part` named
`meshName#primitiveIndex` (`mesh{i}` for an unnamed mesh) with its material's name (None when
unnamed) and its `GltfSource`. Morph targets keep position deltas (turned by the same linear
part), are named by `mesh.extras.targetNames` (`target{i}` where missing or empty, `name#i` for
a repeat), merged by name across meshes in order of first use (all of a mesh's names when its
first triangle primitive is read), and zero where a primitive lacks one.

Buffers are read safely and every decoded value is charged to a budget (`gltf_data.py`), with
the same counts as the Rust reader, so both refuse the same files. KHR_mesh_quantization is
integer accessors (decoded as the spec says); extensions about looks (EXT_texture_webp,
materials, lights, ...) are ignored even where required; Draco and KHR_meshopt_compression are
refused by name.

Each glTF animation with morph `weights` channels becomes one weights `Animation` sampled at
`fps` from t = 0 to its last key; translation, rotation and scale channels are ignored.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import FaceretError, file_error
from .files import read_regular
from .gltf_data import (
    Budget,
    Doc,
    MalformedError,
    accessor,
    decode_meshopt_views,
    load_buffers,
    parse_container,
)
from .mesh import Animation, GltfSource, Mesh, Part

# required extensions that change geometry and that faceret cannot decode, with what to do
_UNSUPPORTED_GEOMETRY = {
    "KHR_draco_mesh_compression": "Draco-compressed geometry is not supported: re-encode the file "
    "with meshopt (`npx @gltf-transform/cli meshopt in.glb out.glb`), which faceret reads",
    "KHR_meshopt_compression": "KHR_meshopt_compression is not supported yet "
    "(EXT_meshopt_compression is)",
}
# largest sampled animation (values)
MAX_SAMPLED_VALUES = 1 << 28

MODE_TRIANGLES = 4
MODE_TRIANGLE_STRIP = 5
MODE_TRIANGLE_FAN = 6


def _local_matrix(node: dict[str, Any]) -> NDArray[np.float64]:
    if "matrix" in node:
        m = np.asarray(node["matrix"], np.float64)
        if m.shape != (16,):
            raise MalformedError("node matrix must have 16 numbers")
        return m.reshape(4, 4).T  # column-major
    t = np.asarray(node.get("translation", [0.0, 0.0, 0.0]), np.float64)
    q = np.asarray(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), np.float64)
    s = np.asarray(node.get("scale", [1.0, 1.0, 1.0]), np.float64)
    if t.shape != (3,) or q.shape != (4,) or s.shape != (3,):
        raise MalformedError("node translation/rotation/scale have the wrong size")
    qn = float(np.linalg.norm(q))
    x, y, z, w = q / qn if qn > 0 else (0.0, 0.0, 0.0, 1.0)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _scene_roots(doc: Doc) -> list[int]:
    """The default scene's root nodes (or the first scene's, or every parentless node)."""
    if doc.get("scenes"):
        scene_index = doc.gltf.get("scene", 0)
        return list(doc.item("scenes", scene_index).get("nodes", []))
    return _parentless(doc)


def _parentless(doc: Doc) -> list[int]:
    nodes = doc.get("nodes")
    children = {c for n in nodes for c in n.get("children", [])}
    return [i for i in range(len(nodes)) if i not in children]


def _traverse(doc: Doc, roots: list[int]) -> list[tuple[int, NDArray[np.float64]]]:
    """(node index, world matrix), parents first, depth-first in child order. Each node is
    visited once (as in the Rust reader), so an invalid cyclic hierarchy cannot loop."""
    visited: set[int] = set()
    stack: list[tuple[int, NDArray[np.float64]]] = [(r, np.eye(4)) for r in reversed(roots)]
    out: list[tuple[int, NDArray[np.float64]]] = []
    while stack:
        i, parent = stack.pop()
        node = doc.item("nodes", i)
        if i in visited:
            continue
        visited.add(i)
        world = parent @ _local_matrix(node)
        stack.extend((c, world) for c in reversed(list(node.get("children", []))))
        out.append((i, world))
    return out


class _Worlds:
    """World transforms of every node, for skin joints: as in the scene where the scene holds
    the node, else down from the parentless nodes, else (a cycle) its own transform."""

    def __init__(self, doc: Doc, scene: list[tuple[int, NDArray[np.float64]]]) -> None:
        self.doc = doc
        self.scene = dict(scene)
        self.all = dict(_traverse(doc, _parentless(doc)))

    def of(self, node: int) -> NDArray[np.float64]:
        if node in self.scene:
            return self.scene[node]
        if node in self.all:
            return self.all[node]
        return _local_matrix(self.doc.item("nodes", node))


def _bind_pose(
    doc: Doc, prim: dict[str, Any], skin_index: Any, n: int, worlds: _Worlds
) -> NDArray[np.float64] | None:
    """Joint world · inverse bind matrix of the joint with the largest total weight over the
    primitive's vertices (the first on ties): where glTF viewers draw a skinned mesh in its bind
    pose. None without joint weights (the node's transform is used)."""
    skin = doc.item("skins", skin_index)
    joints = list(skin.get("joints", []))
    totals = np.zeros(len(joints), np.float64)
    attrs = prim["attributes"]
    s = 0
    while f"JOINTS_{s}" in attrs and f"WEIGHTS_{s}" in attrs:
        jacc = doc.item("accessors", attrs[f"JOINTS_{s}"])
        if jacc.get("componentType") not in (5121, 5123):
            raise MalformedError(f"JOINTS_{s} must hold unsigned bytes or shorts")
        slots = accessor(doc, attrs[f"JOINTS_{s}"], "VEC4")
        weights = accessor(doc, attrs[f"WEIGHTS_{s}"], "VEC4")
        if slots.shape[0] != n or weights.shape[0] != n:
            raise MalformedError(
                f"JOINTS_{s} / WEIGHTS_{s} hold {slots.shape[0]} / {weights.shape[0]} elements "
                f"for {n} vertices"
            )
        w = weights.astype(np.float32).ravel()  # the Rust reader sums float32 weights
        j = slots.ravel().astype(np.int64)
        moving = w > 0  # zero, negative and NaN weights move nothing
        if moving.any() and j[moving].max() >= len(joints):
            raise MalformedError(
                f"JOINTS_{s} refers to joint {int(j[moving].max())} of a skin with "
                f"{len(joints)} joints"
            )
        for slot, weight in zip(j[moving].tolist(), w[moving].tolist(), strict=True):
            totals[slot] += weight  # in order, in float64, as the Rust reader
        s += 1
    if not (totals > 0).any():
        return None
    best = int(np.argmax(totals))
    if "inverseBindMatrices" in skin:
        m = accessor(doc, skin["inverseBindMatrices"], "MAT4")
        if m.shape[0] <= best:
            raise MalformedError(
                f"skin {skin_index}: {m.shape[0]} inverse bind matrices for {len(joints)} joints"
            )
        inverse_bind = m[best].reshape(4, 4).T  # column-major
    else:
        inverse_bind = np.eye(4)
    return worlds.of(joints[best]) @ inverse_bind


def _primitive_triangles(mode: int, idx: NDArray[np.int64]) -> NDArray[np.int64]:
    """Triangles of a primitive's index list; strips and fans as the glTF spec defines them
    (degenerate triangles kept, as in the Rust reader)."""
    n = idx.size
    if mode == MODE_TRIANGLES:
        return idx[: n - n % 3].reshape(-1, 3)
    if n < 3:
        return np.zeros((0, 3), np.int64)
    i = np.arange(n - 2)
    if mode == MODE_TRIANGLE_STRIP:  # glTF: {v_i, v_(i+1+i%2), v_(i+2-i%2)}
        return np.stack([idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]], axis=1)
    # fan, glTF: {v_(i+1), v_(i+2), v_0}
    return np.stack([idx[i + 1], idx[i + 2], np.full(n - 2, idx[0])], axis=1)


def _target_names(mesh: dict[str, Any]) -> list[str]:
    """Names of a mesh's morph targets (as many as its primitive with the most): from
    `extras.targetNames`, `target{i}` where missing or empty, `name#i` for a repeated name."""
    count = max((len(p.get("targets", [])) for p in mesh["primitives"]), default=0)
    extras = mesh.get("extras")
    given = extras.get("targetNames") if isinstance(extras, dict) else None
    if not isinstance(given, list):
        given = []
    names: list[str] = []
    for i in range(count):
        g = given[i] if i < len(given) else None
        name = g if isinstance(g, str) and g else f"target{i}"
        names.append(f"{name}#{i}" if name in names else name)
    return names


def _sample(
    interp: str, times: NDArray[np.float64], values: NDArray[np.float64], t: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Sample a (K, M) key array (CUBICSPLINE: (K, 3, M)) at times `t` → (F, M)."""
    k = times.size
    if interp == "CUBICSPLINE":
        vals = values[:, 1]
    else:
        vals = values
    if k == 1:
        return np.repeat(vals[:1], t.size, axis=0)
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, k - 2)
    t0 = times[seg]
    t1 = times[seg + 1]
    dt = t1 - t0
    s = np.where(dt > 0, (t - t0) / np.where(dt > 0, dt, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)[:, None]
    before = (t <= times[0])[:, None]
    after = (t >= times[-1])[:, None]
    if interp == "STEP":
        out = np.where(s >= 1.0, vals[seg + 1], vals[seg])
    elif interp == "CUBICSPLINE":
        v0 = vals[seg]
        v1 = vals[seg + 1]
        b0 = values[seg, 2] * dt[:, None]
        a1 = values[seg + 1, 0] * dt[:, None]
        s2 = s * s
        s3 = s2 * s
        out = (
            (2 * s3 - 3 * s2 + 1) * v0
            + (s3 - 2 * s2 + s) * b0
            + (-2 * s3 + 3 * s2) * v1
            + (s3 - s2) * a1
        )
    else:
        out = vals[seg] * (1 - s) + vals[seg + 1] * s
    out = np.where(before, vals[0], out)
    return np.where(after, vals[-1], out)


def _read_regular(path: Path) -> bytes:
    """A FIFO or device named `x.glb` would block or never end."""
    return read_regular(path)


def _build(path: Path, fps: float) -> tuple[Mesh, list[Animation]]:
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise FaceretError(f"{path}: the sampling rate must be positive, got {fps!r}")
    data = _read_regular(path)
    gltf, glb_bin = parse_container(path, data)
    required = gltf.get("extensionsRequired", [])
    for ext, why in _UNSUPPORTED_GEOMETRY.items():
        if isinstance(required, list) and ext in required:
            raise file_error(path, f"requires {ext}: {why}")
    buffers, external = load_buffers(path, gltf, glb_bin)
    doc = Doc(path, gltf, buffers, Budget(len(data) + external))
    del data
    decode_meshopt_views(doc)
    mesh = _build_mesh(doc)
    mesh.validate(str(path))
    return mesh, _animations(doc, fps)


def _build_mesh(doc: Doc) -> Mesh:
    positions: list[NDArray[np.float64]] = []
    triangles: list[NDArray[np.int64]] = []
    parts: list[Part] = []
    morph_names: list[str] = []  # merged by name, in order of first use
    morph_index: dict[str, int] = {}
    # per primitive block: (vertex offset, count, {morph index: deltas})
    blocks: list[tuple[int, int, dict[int, NDArray[np.float64]]]] = []
    vertex_base = 0
    tri_base = 0
    scene = _traverse(doc, _scene_roots(doc))
    worlds = _Worlds(doc, scene)
    for node_index, world in scene:
        node = doc.item("nodes", node_index)
        if "mesh" not in node:
            continue
        mesh_index = node["mesh"]
        gmesh = doc.item("meshes", mesh_index)
        mesh_name = gmesh.get("name") or f"mesh{mesh_index}"
        names = _target_names(gmesh)
        doc.budget.charge(len(names), f"naming the morph targets of mesh '{mesh_name}'")
        for p_index, prim in enumerate(gmesh["primitives"]):
            where = f"mesh '{mesh_name}' primitive {p_index}"
            attrs = prim["attributes"]
            if "POSITION" not in attrs:
                continue
            mode = prim.get("mode", MODE_TRIANGLES)
            if mode not in (MODE_TRIANGLES, MODE_TRIANGLE_STRIP, MODE_TRIANGLE_FAN):
                continue  # points and lines
            try:
                pos = accessor(doc, attrs["POSITION"], "VEC3")
                n = pos.shape[0]
                if "indices" in prim:
                    idx = accessor(doc, prim["indices"], as_index=True)[:, 0]
                else:
                    doc.budget.charge(n, f"listing {n} vertices")
                    idx = np.arange(n, dtype=np.int64)
                if idx.size and idx.max() >= n:
                    raise MalformedError(f"index {int(idx.max())} ≥ vertex count {n}")
                tris = _primitive_triangles(mode, idx)
                if tris.shape[0] == 0:
                    continue
                doc.budget.charge(
                    3 * n + 3 * tris.shape[0], f"adding {n} vertices and {tris.shape[0]} triangles"
                )
                transform = world
                if "skin" in node:
                    pose = _bind_pose(doc, prim, node["skin"], n, worlds)
                    transform = world if pose is None else pose
                merged: list[int] = []
                for name in names:  # every target the mesh names exists in the merged mesh
                    if name not in morph_index:
                        doc.budget.charge(3 * vertex_base, f"a new morph target '{name}'")
                        morph_index[name] = len(morph_names)
                        morph_names.append(name)
                    merged.append(morph_index[name])
                doc.budget.charge(
                    3 * n * len(morph_names),
                    f"{len(morph_names)} morph targets over {n} more vertices",
                )
                linear = transform[:3, :3]
                deltas: dict[int, NDArray[np.float64]] = {}
                for t_index, target in enumerate(prim.get("targets", [])):
                    if "POSITION" not in target:
                        continue
                    d = accessor(doc, target["POSITION"], "VEC3")
                    if d.shape[0] != n:
                        raise MalformedError(
                            f"morph target {t_index} has {d.shape[0]} offsets for {n} vertices"
                        )
                    if t_index < len(merged):
                        deltas[merged[t_index]] = d @ linear.T
            except MalformedError as e:
                raise MalformedError(f"{where}: {e}") from None
            positions.append(pos @ linear.T + transform[:3, 3])
            triangles.append(tris + vertex_base)
            material = prim.get("material")
            material_name = None
            if material is not None:
                material_name = doc.item("materials", material).get("name") or None
            source = GltfSource(
                node=node_index,
                node_name=node.get("name") or None,
                mesh=mesh_index,
                mesh_name=gmesh.get("name") or None,
                primitive=p_index,
                skin=node.get("skin"),
                first_vertex=vertex_base,
                vertex_count=n,
                transform=tuple(float(x) for x in transform.T.ravel()),
                targets=tuple(merged),
            )
            name = f"{mesh_name}#{p_index}"
            parts.append(Part(name, material_name, tri_base, tris.shape[0], source))
            blocks.append((vertex_base, n, deltas))
            vertex_base += n
            tri_base += tris.shape[0]
    if not positions:
        raise file_error(doc.path, "no triangle mesh primitive with POSITION")
    morph = np.zeros((len(morph_names), vertex_base, 3), np.float32)
    for base, n, deltas in blocks:
        for m, d in deltas.items():
            morph[m, base : base + n] = d
    return Mesh(
        positions=np.concatenate(positions).astype(np.float32),
        triangles=np.concatenate(triangles).astype(np.int64),
        parts=parts,
        morph_names=morph_names,
        morph_deltas=morph,
    )


def _animations(doc: Doc, fps: float) -> list[Animation]:
    """One weights animation per glTF animation with `weights` channels. Its curves are the
    morph target names of the animated meshes, in order of first use; a later channel wins
    where two drive the same name. Frame times are rounded to float32 like the key times (as
    in the Rust reader), so a frame that lands on a key sees that key."""
    out: list[Animation] = []
    fps32 = float(np.float32(fps))
    for a_index, anim in enumerate(doc.get("animations")):
        a_name = anim.get("name") or f"animation{a_index}"
        samplers = anim.get("samplers", [])
        curves: list[str] = []
        column_of: dict[str, int] = {}
        channels: list[tuple[list[int], NDArray[np.float64], NDArray[np.float64], str]] = []
        for c_index, channel in enumerate(anim.get("channels", [])):
            target = channel["target"]
            if target.get("path") != "weights":
                continue
            node = doc.item("nodes", target.get("node"))
            if "mesh" not in node:
                continue
            names = _target_names(doc.item("meshes", node["mesh"]))
            doc.budget.charge(len(names), f"animation '{a_name}' channel {c_index}")
            columns: list[int] = []
            for name in names:
                if name not in column_of:
                    column_of[name] = len(curves)
                    curves.append(name)
                columns.append(column_of[name])
            where = f"animation '{a_name}' channel {c_index}"
            s_index = channel["sampler"]
            if not isinstance(s_index, int) or not 0 <= s_index < len(samplers):
                raise MalformedError(f"{where}: no sampler {s_index!r}")
            sampler = samplers[s_index]
            interp = sampler.get("interpolation", "LINEAR")
            if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
                raise MalformedError(f"{where}: unknown interpolation {interp!r}")
            times = accessor(doc, sampler["input"], "SCALAR")[:, 0]  # float32 values
            if not np.isfinite(times).all() or (np.diff(times) < 0).any():
                raise MalformedError(f"{where}: key times must be finite and increasing")
            values = accessor(doc, sampler["output"], "SCALAR")[:, 0]
            k = times.size
            m = len(columns)
            per_key = 3 * m if interp == "CUBICSPLINE" else m
            if values.size != k * per_key:
                raise MalformedError(
                    f"{where}: {values.size} weight values for {k} keys of {m} morph targets "
                    f"({interp})"
                )
            if not np.isfinite(values).all():
                raise MalformedError(f"{where}: non-finite weight values")
            shape = (k, 3, m) if interp == "CUBICSPLINE" else (k, m)
            channels.append((columns, times, values.reshape(shape), interp))
        if not channels or not curves:
            continue
        duration = max(0.0, max(float(c[1][-1]) for c in channels))
        frames_f = math.floor(duration * fps32 + 1e-4) + 1
        if frames_f * len(curves) > MAX_SAMPLED_VALUES:
            raise MalformedError(f"animation '{a_name}': {duration} s at {fps} fps is too long")
        frames = int(frames_f)
        sampled = sum(len(c[0]) for c in channels)
        doc.budget.charge(
            frames * (len(curves) + sampled), f"sampling {frames} frames of {len(curves)} curves"
        )
        t = (np.arange(frames, dtype=np.float64) / fps32).astype(np.float32).astype(np.float64)
        weights = np.zeros((frames, len(curves)), np.float32)
        for columns, times, values, interp in channels:
            weights[:, columns] = _sample(interp, times, values, t)
        out.append(Animation(name=a_name, fps=float(fps), curve_names=curves, weights=weights))
    return out


def load_gltf(path: str | Path, fps: float = 30.0) -> tuple[Mesh, list[Animation]]:
    """Load a .gltf/.glb file: the merged triangle mesh and its morph-weight animations.

    Every error, including a malformed or truncated file, is a `FaceretError` naming the file.
    """
    p = Path(path)
    try:
        return _build(p, fps)
    except FaceretError:
        raise
    except MalformedError as e:
        raise file_error(p, f"malformed glTF: {e}") from None
    except Exception as e:  # any structural problem in untrusted JSON/binary data
        kind = type(e).__name__
        raise file_error(p, f"malformed glTF ({kind}: {e})") from None


__all__ = ["load_gltf"]
