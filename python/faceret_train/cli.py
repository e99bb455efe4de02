"""`faceret-train`: the trainer's command line (data preparation now; training comes next)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import FaceretError


def _load_mesh(path: Path):  # noqa: ANN202 - returns faceret_train.mesh.Mesh
    suffix = path.suffix.lower()
    if suffix == ".obj":
        from .io_obj import load_obj

        return load_obj(path)
    if suffix in (".glb", ".gltf"):
        from .io_gltf import load_gltf

        return load_gltf(path)[0]
    raise FaceretError(f"{path}: unknown mesh type (expected .obj, .gltf or .glb)")


def cmd_tables(args: argparse.Namespace) -> None:
    from .landmarks import LANDMARK_NAMES, LandmarkFile
    from .tables import PoolingTables

    mesh = _load_mesh(args.mesh)
    lm = LandmarkFile.load(args.landmarks).landmarks88(mesh.positions, str(args.landmarks))
    t = PoolingTables.compute(mesh.positions, mesh.edges(), lm)
    if args.json:
        summary = {
            "vertices": mesh.vertex_count,
            "landmarks": t.landmarks.tolist(),
            "landmark_names": LANDMARK_NAMES,
            "region_sizes": t.region_sizes.tolist(),
        }
        print(json.dumps(summary))
        return
    print(f"{args.mesh}: {mesh.vertex_count} vertices, {len(lm)} landmarks")
    for k, (v, size) in enumerate(zip(t.landmarks.tolist(), t.region_sizes.tolist(), strict=True)):
        print(f"  {k:>3}  {LANDMARK_NAMES[k]:<18} {v:>7}  {size:>7}")


def cmd_demo(args: argparse.Namespace) -> None:
    from .demo import generate_demo

    generate_demo(args.out)


def cmd_vectors(args: argparse.Namespace) -> None:
    from .vectors import main as vectors_main

    vectors_main(["--out", str(args.out)])


def cmd_ict_import(args: argparse.Namespace) -> None:
    from .ict import import_command

    import_command(args.facexmodel, args.out)


def cmd_landmark_figure(args: argparse.Namespace) -> None:
    from .figures import ict_landmark_figure

    ict_landmark_figure(args.npz, args.out)
    print(f"wrote {args.out}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="faceret-train", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("tables", help="the 88 landmarks and region sizes of a rest mesh")
    t.add_argument("mesh", type=Path)
    t.add_argument("--landmarks", type=Path, required=True)
    t.add_argument("--json", action="store_true")
    t.set_defaults(run=cmd_tables)

    d = sub.add_parser("demo", help="regenerate the built-in procedural demo pair")
    d.add_argument("--out", type=Path, default=Path("models/demo"))
    d.set_defaults(run=cmd_demo)

    v = sub.add_parser("vectors", help="rewrite the cross-language table test vectors")
    v.add_argument("--out", type=Path, default=Path("tests/vectors"))
    v.set_defaults(run=cmd_vectors)

    i = sub.add_parser("ict-import", help="pack an ICT-FaceKit FaceXModel/ folder into an npz")
    i.add_argument("facexmodel", type=Path)
    i.add_argument("--out", type=Path, required=True)
    i.set_defaults(run=cmd_ict_import)

    f = sub.add_parser("landmark-figure", help="picture of the 88 landmarks on the ICT neutral")
    f.add_argument("npz", type=Path, help="ict_face.npz")
    f.add_argument("--out", type=Path, default=Path("docs/landmarks88.png"))
    f.set_defaults(run=cmd_landmark_figure)
    return p


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    try:
        args.run(args)
    except FaceretError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
