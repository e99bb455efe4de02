"""Regression tests of the hardening findings (issues 11 and 18) on the readers: the OBJ
reader's fast paths read exactly what its exact path (and the Rust reader) reads, its parts
are limited; the neighbour-count limit and tie-breaking of the tables; bundle manifests and
landmark files as strict as Rust's (the cases in tests/fixtures/strict/); wide Live Link takes
limited."""

from __future__ import annotations

import json
import random
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_hardening import run_cli

from faceret_train.bundle.read import check_manifest, load_bundle
from faceret_train.characters import obj_polygons as io_polygons
from faceret_train.characters.obj_polygons import parse_obj_polygons
from faceret_train.core import obj as io_obj
from faceret_train.core.errors import FaceretError
from faceret_train.core.jsonfile import MAX_DEPTH, parse_json
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.obj import parse_obj
from faceret_train.core.paths import REPO_ROOT
from faceret_train.core.tables import MAX_NEIGHBOURS, NeighborTable, PoolingTables

DEMO = REPO_ROOT / "models" / "demo"
STRICT = REPO_ROOT / "tests" / "fixtures" / "strict"


# --------------------------------------------------------------------------- OBJ reader


def _exact_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """Turn the numpy fast paths off: every line takes the exact path."""
    monkeypatch.setattr(io_polygons, "_vertex_chunk", lambda lines: None)
    monkeypatch.setattr(io_polygons, "_face_chunk", lambda lines: None)
    monkeypatch.setattr(io_polygons, "_long_face", lambda raw: None)


def _outcome(text: bytes) -> tuple[Any, ...]:
    try:
        p = parse_obj_polygons(text, "r.obj")
    except FaceretError as e:
        return ("error", str(e))
    return (
        p.positions.tobytes(),
        p.sizes.tolist(),
        p.indices.tolist(),
        p.lines.tolist(),
        p.part_names,
        p.part_materials,
        p.part_starts,
    )


_TOKENS = [
    "0", "1", "-1", "2", "3", "7", "12", "1.5", "-0.25", ".5", "5.", "1e3", "1E-2", "+4", "nan",
    "inf", "1_0", "x", "0x10", "1e", "--1", "", "1/1", "2//3", "3/4/5", "/2", "-2/1", "0",
    "99999999999", "4294967297", "99999999999999999999999", "#", "# c", "\x0b", "\x0c", "\xa0",
]  # fmt: skip
_KEYWORDS = ["v", "f", "fo", "vt", "vn", "o", "g", "usemtl", "s", "#", "", " v", "\tf", "v\x0b"]


def _random_obj(rng: random.Random) -> bytes:
    """OBJ-like text: mostly lines the fast paths take, some of every other kind (parts,
    comments, odd whitespace, bad numbers), so both paths meet valid and broken files."""
    lines = [f"v {rng.random():.4f} {rng.random():.4f} {rng.random():.4f}" for _ in range(4)]
    vertices, garbage = 4, rng.choice([0.0, 0.05, 0.3])
    for _ in range(rng.randrange(1, 40)):
        r = rng.random()
        if r < garbage:
            kw = rng.choice(_KEYWORDS)
            toks = [rng.choice(_TOKENS) for _ in range(rng.randrange(0, 6))]
            lines.append(kw + " " + " ".join(toks))
        elif r < 0.5:
            lines.append("v " + " ".join(f"{rng.uniform(-2, 2):.3g}" for _ in range(3)))
            vertices += 1
        elif r < 0.6:
            lines.append(rng.choice(["o head", "g a b", "usemtl skin", "usemtl", "s 1", "vt 0 0"]))
        else:
            corners = [str(rng.randrange(1, vertices + 2)) for _ in range(rng.randrange(3, 7))]
            if rng.random() < 0.3:
                corners = [c + "/1/1" for c in corners]
            lines.append("f " + " ".join(corners))
    ending = rng.choice(["\n", "\r\n"])
    return ending.join(lines).encode("utf-8") + ending.encode()


def test_fast_paths_read_exactly_what_the_exact_path_reads(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = random.Random(11)
    texts = [_random_obj(rng) for _ in range(400)]
    big = b"".join(f"v {i} {i % 7} 0.5\n".encode() for i in range(3000))
    big += b"".join(f"f {i + 1} {i + 2} {i + 3} {i + 4}\n".encode() for i in range(2000))
    texts.append(big)
    texts.append(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf" + b" 1 2 3" * 20000 + b"\n")  # a huge face
    fast = [_outcome(t) for t in texts]
    monkeypatch.setattr(io_polygons, "_CHUNK_BYTES", 300)  # many chunk ends, huge-face windows
    small_chunks = [_outcome(t) for t in texts]
    _exact_only(monkeypatch)
    exact = [_outcome(t) for t in texts]
    for t, f, c, e in zip(texts, fast, small_chunks, exact, strict=True):
        assert f == e == c, t[:300]
    read = sum(1 for f in fast if f[0] != "error")
    assert 100 < read < len(texts) - 50, read  # both files read and files refused


def test_lines_end_at_newlines_only_as_in_rust() -> None:
    # Python's splitlines() would cut at \x0c, \x1c, \x85, \u2028...: Rust's lines() does not
    text = "v 0 0 0\nv 1 0 0\x0cv 5 5 5\nv 0 1 0\x85\no a\u2028b\nf 1 2 3\n"
    mesh = parse_obj(text, "ff.obj")
    assert mesh.vertex_count == 3 and mesh.triangle_count == 1
    assert [p.name for p in mesh.parts] == ["a\u2028b/"]
    # a vertical tab is no separator for Rust's split_ascii_whitespace
    with pytest.raises(FaceretError, match=r"vt\.obj:2: '1\x0b2' is not a number"):
        parse_obj("v 0 0 0\nv 1\x0b2 0 0\nv 0 1 0\nf 1 2 3\n", "vt.obj")


@pytest.mark.parametrize(
    "index", ["99999999999999999999999", "9223372036854775808", "4294967297", "-99999999999"]
)
def test_huge_obj_indices_are_line_errors(index: str) -> None:
    with pytest.raises(FaceretError, match=r"^big\.obj:4: "):
        parse_obj(f"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 {index}\n", "big.obj")


def test_obj_files_that_are_not_files(tmp_path: Path) -> None:
    with pytest.raises(FaceretError, match=r"not a regular file \(a folder\)"):
        io_obj.load_obj(tmp_path)
    p = tmp_path / "bin.obj"
    p.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(FaceretError, match="bin.obj"):
        io_obj.load_obj(p)


def test_obj_reader_agrees_with_rust_on_tricky_files(tmp_path: Path) -> None:
    from test_cross_rust import faceret_bin

    exe = faceret_bin()
    rng = random.Random(5)
    texts = [_random_obj(rng) for _ in range(60)] + [
        b"v 0 0 0\nv 1 0 0\x0cv 5 5 5\nv 0 1 0\x85\nf 1 2 3\n",
        b"\xa0v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 # c\nf -1 -2 -3\nfo 1 2 3\n",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n",
        b"v 0 0 0\nv 1 0 3.40282356e38\nv 0 1 0\nf 1 2 3\n",
    ]
    for k, text in enumerate(texts):
        path = tmp_path / f"t{k}.obj"
        path.write_bytes(text)
        r = subprocess.run(
            [str(exe), "inspect", str(path), "--json"], capture_output=True, text=True, check=False
        )
        try:
            mesh = io_obj.load_obj(path)
        except FaceretError as e:
            where = str(e).split(": ", 1)[0]
            assert r.returncode != 0, (text, str(e), r.stdout)
            assert where in r.stderr, (text, str(e), r.stderr)
            continue
        assert r.returncode == 0, (text, r.stderr)
        info = json.loads(r.stdout)
        assert (info["vertices"], info["triangles"]) == (mesh.vertex_count, mesh.triangle_count)


# --------------------------------------------------------------------------- tables


def _fan(corners: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(1, corners) / corners * 2 * np.pi
    pos = np.concatenate([[[0, 0, 0]], np.stack([np.cos(t), np.sin(t), 0 * t], 1)])
    tris = np.array([[0, i, i + 1] for i in range(1, corners - 1)], np.int64)
    from faceret_train.core.mesh import Mesh

    return pos.astype(np.float32), Mesh(positions=pos.astype(np.float32), triangles=tris).edges()


def test_a_vertex_with_too_many_neighbours_is_refused() -> None:
    _, edges = _fan(MAX_NEIGHBOURS + 1)
    assert NeighborTable.from_edges(MAX_NEIGHBOURS + 1, edges).width == MAX_NEIGHBOURS + 1
    _, edges = _fan(MAX_NEIGHBOURS + 2)
    with pytest.raises(FaceretError, match="vertex 0 has 257 neighbours"):
        NeighborTable.from_edges(MAX_NEIGHBOURS + 2, edges)
    pos, edges = _fan(26719)  # the polygon: padded tables of over 4 GB
    with pytest.raises(FaceretError, match="26718 neighbours.*split the huge polygon"):
        PoolingTables.compute(pos, edges, np.arange(0, 88 * 300, 300))


def test_rust_refuses_the_same_polygon(tmp_path: Path) -> None:
    from test_cross_rust import faceret_bin

    exe = faceret_bin()
    lm = tmp_path / "lm.json"
    LandmarkFile(indices=list(range(0, 204, 3))).save(lm)
    for corners, refused in ((MAX_NEIGHBOURS + 1, False), (MAX_NEIGHBOURS + 2, True)):
        obj = tmp_path / f"fan{corners}.obj"
        pos, _ = _fan(corners)
        lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in pos.tolist()]
        lines.append("f " + " ".join(str(i + 1) for i in range(corners)))
        obj.write_text("\n".join(lines) + "\n")
        r = subprocess.run([str(exe), "tables", str(obj), "--landmarks", str(lm)], text=True,
                           capture_output=True, check=False)  # fmt: skip
        code, err = run_cli(["tables", str(obj), "--landmarks", str(lm)])
        assert (r.returncode != 0) == refused == (code != 0), (r.stderr, err)
        if refused:
            assert "257 neighbours" in r.stderr and "257 neighbours" in err


# --------------------------------------------------------------------------- strict files


def _strict(name: str, kind: str) -> list[tuple[str, str]]:
    doc = json.loads((STRICT / name).read_text())
    return [(c["case"], c["text"]) for c in doc[kind]]


@pytest.mark.parametrize(("case", "text"), _strict("manifests.json", "refused"))
def test_manifests_rust_refuses_are_refused(case: str, text: str) -> None:
    p = Path("faceret.json")
    with pytest.raises(FaceretError, match=r"^faceret\.json: "):
        check_manifest(parse_json(text.encode(), p, "a faceret bundle manifest"), p)


@pytest.mark.parametrize(("case", "text"), _strict("manifests.json", "accepted"))
def test_manifests_rust_takes_are_taken(case: str, text: str) -> None:
    p = Path("faceret.json")
    entries = check_manifest(parse_json(text.encode(), p, "a faceret bundle manifest"), p)
    assert entries["a"].vertices > 0


@pytest.mark.parametrize(("case", "text"), _strict("landmark_files.json", "refused"))
def test_landmark_files_rust_refuses_are_refused(case: str, text: str, tmp_path: Path) -> None:
    p = tmp_path / "lm.json"
    p.write_text(text)
    with pytest.raises(FaceretError, match=str(p)):
        LandmarkFile.load(p)


@pytest.mark.parametrize(("case", "text"), _strict("landmark_files.json", "accepted"))
def test_landmark_files_rust_takes_are_taken(case: str, text: str, tmp_path: Path) -> None:
    p = tmp_path / "lm.json"
    p.write_text(text)
    assert len(LandmarkFile.load(p).indices) == 68


def test_json_nesting_limit_is_serde_jsons() -> None:
    ok = b"[" * MAX_DEPTH + b"]" * MAX_DEPTH
    assert parse_json(ok, "x.json", "JSON") is not None
    with pytest.raises(FaceretError, match="nested 128 levels"):
        parse_json(b"[" + ok + b"]", "x.json", "JSON")
    assert parse_json(b'{"a": "[[[[[[" }', "x.json", "JSON") == {"a": "[[[[[["}  # in a string


def _bundle_copy(tmp_path: Path, **manifest: Any) -> Path:
    d = tmp_path / "bundle"
    shutil.copytree(DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*"))
    m = json.loads((d / "faceret.json").read_text())
    m.update(manifest)
    (d / "faceret.json").write_text(json.dumps(m))
    return d


def test_bundle_model_outside_the_folder_is_refused(tmp_path: Path) -> None:
    for name in ("/etc/passwd", "../x"):
        d = _bundle_copy(tmp_path, model=name)
        with pytest.raises(FaceretError, match="must be a file name inside the bundle folder"):
            load_bundle(d)
        shutil.rmtree(d)


def test_bundle_reader_agrees_with_rust(tmp_path: Path) -> None:
    from test_cross_rust import faceret_bin

    exe = faceret_bin()
    for case, text in _strict("manifests.json", "refused")[:12]:
        d = _bundle_copy(tmp_path)
        (d / "faceret.json").write_text(text)
        r = subprocess.run(
            [str(exe), "run", str(DEMO / "source_test_anim.glb"), "--model", str(d)]
            + ["-o", str(tmp_path / "out.glb")],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode != 0 and "faceret.json" in r.stderr, (case, r.stderr)
        with pytest.raises(FaceretError, match="faceret.json"):
            load_bundle(d)
        shutil.rmtree(d)


# --------------------------------------------------------------------------- limits (issue 18)


def test_obj_parts_are_limited_and_a_byte_order_mark_is_skipped() -> None:
    """Issue 18: 400,000 `g` lines (7 MB) took 1.4 GB in Rust and 50 s here; the readers stop
    at MAX_PARTS parts. A byte order mark made the first `v` line a keyword of its own."""
    head = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
    body = "".join(f"g g{i}\nf 1 2 3\n" for i in range(io_obj.MAX_PARTS))
    assert len(parse_obj(head + body, "g.obj").parts) == io_obj.MAX_PARTS
    line = 3 + 2 * io_obj.MAX_PARTS + 2
    with pytest.raises(FaceretError, match=rf"^g\.obj:{line}: more than {io_obj.MAX_PARTS} parts"):
        parse_obj(head + body + "g one_too_many\nf 1 2 3\n", "g.obj")
    assert parse_obj(b"\xef\xbb\xbf" + head.encode() + b"f 1 2 3\n", "bom.obj").vertex_count == 3


def test_wide_takes_are_limited() -> None:
    from faceret_train.core.livelink import MAX_COLUMNS, parse_livelink_csv

    def wide(n: int) -> str:
        names = ",".join(f"c{i}" for i in range(n))
        return f"Timecode,BlendShapeCount,{names}\n00:00:00:00.000,1,{','.join(['0'] * n)}\n"

    assert len(parse_livelink_csv(wide(MAX_COLUMNS - 2), "w.csv").curve_names) == MAX_COLUMNS - 2
    with pytest.raises(FaceretError, match=rf"^w\.csv:1: the header has {MAX_COLUMNS + 1} columns"):
        parse_livelink_csv(wide(MAX_COLUMNS - 1), "w.csv")


def test_ties_are_broken_by_hops_then_by_index() -> None:
    """The tie-breaking now runs one landmark at a time (it kept a (vertices × 88) hop table:
    1.1 GB for a million coincident vertices); the rule written out agrees."""
    from faceret_train.core.tables import assign_regions

    positions = np.zeros((12, 3), np.float32)
    positions[[3, 8]] = [1, 0, 0]
    edges = np.array([[i, i + 1] for i in range(11)], np.int64)
    landmarks = np.array([0, 5, 11, 3, 8], np.int64)
    got = assign_regions(positions, edges, landmarks)
    hops = [[abs(v - int(lm)) for v in range(12)] for lm in landmarks]  # a chain: |v - l| hops
    for v in range(12):
        tied = [k for k in range(5) if (positions[landmarks[k]] == positions[v]).all()]
        assert got[v] == min(tied, key=lambda k: (hops[k][v], k)), v
