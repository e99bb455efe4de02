"""`faceret-train`: the trainer's command line, every subcommand in one place.

Each subcommand is a section: its arguments (`_NAME_parser`) beside its handler (`cmd_NAME`),
which reads the options, calls the domain modules and prints what the user reads. Handlers
import the trainer's heavier modules (torch, scipy, matplotlib) when they run, so
`faceret-train tables` does not load the trainer. `main` turns every failure into one line.
`python -m faceret_train.demo` and `python -m faceret_train.vectors` run `demo_main` and
`vectors_main`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import urllib.parse
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from .bundle.evaluate import UNIT_SCALE
from .characters.ict import AREAS, PAIRS, CharacterSpec
from .characters.landmarks_auto import DEFAULT_TEMPLATE, TEMPLATE_VERTICES
from .characters.landmarks_eval import Face
from .core.atomic import check_writable_folder, write_text_atomic
from .core.errors import FaceretError
from .core.guard import OutputGuard
from .core.load import load_mesh
from .core.paths import DEFAULT_NPZ, VECTORS_DIR
from .data import Character, load_character
from .methods import DEFAULT_METHOD, METHOD_NAMES
from .methods.align import ALIGNMENTS
from .methods.rig_match import MATCHES, PAIRINGS

Subparsers = argparse._SubParsersAction  # what `add_subparsers` returns

Named = tuple["str | Path | None", str]  # a path (None: not given) and what it is, for errors


def _guard(inputs: list[Named], outputs: list[Named]) -> None:
    """Every command that writes checks first, as `faceret run` does (core/guard.py): no
    output over an input, over another output, or over anything but a regular file."""
    guard = OutputGuard()
    for path, what in inputs:
        guard.input(path, what)
    for path, what in outputs:
        if path is not None:
            guard.output(path, what)


# --------------------------------------------------------------------------- tables, vectors


def _tables_parser(sub: Subparsers) -> None:
    t = sub.add_parser("tables", help="the 88 landmarks and region sizes of a rest mesh")
    t.add_argument("mesh", type=Path)
    t.add_argument("--landmarks", type=Path, required=True)
    t.add_argument("--json", action="store_true")
    t.set_defaults(run=cmd_tables)


def cmd_tables(args: argparse.Namespace) -> None:
    from .core.landmarks import LANDMARK_NAMES, LandmarkFile
    from .core.tables import PoolingTables

    mesh = load_mesh(args.mesh)
    lm = LandmarkFile.load(args.landmarks).landmarks88(mesh.positions, str(args.landmarks))
    try:
        t = PoolingTables.compute(mesh.positions, mesh.edges(), lm)
    except FaceretError as e:  # name the files, as the Rust CLI does
        raise FaceretError(f"{args.mesh} with {args.landmarks}: {e}") from None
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


def _vectors_parser(sub: Subparsers) -> None:
    v = sub.add_parser("vectors", help="rewrite the cross-language table test vectors")
    v.add_argument("--out", type=Path, default=Path("tests/vectors"))
    v.set_defaults(run=cmd_vectors)


def cmd_vectors(args: argparse.Namespace) -> None:
    from .core.vectors import write_vectors

    for path in write_vectors(Path(args.out)):
        print(f"wrote {path}")


def vectors_main(argv: list[str] | None = None) -> None:
    """`python -m faceret_train.vectors [--out DIR]`."""
    parser = argparse.ArgumentParser(description="Write the cross-language table test vectors.")
    parser.add_argument("--out", type=Path, default=VECTORS_DIR)
    cmd_vectors(parser.parse_args(argv))


# --------------------------------------------------------------------------- the demo pair


def _demo_parser(sub: Subparsers) -> None:
    d = sub.add_parser("demo", help="regenerate the built-in procedural demo pair")
    d.add_argument("--out", type=Path, default=Path("models/demo"))
    d.set_defaults(run=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> None:
    from .characters.demo import generate_demo

    generate_demo(args.out)


def demo_main(argv: list[str] | None = None) -> int:
    """`python -m faceret_train.demo [--out DIR] [--preview PNG]`: the pair, its summary."""
    from .characters.demo import generate_demo, render_preview

    ap = argparse.ArgumentParser(
        prog="python -m faceret_train.demo",
        description="A procedural demo pair of face-like characters with the same blendshapes "
        "on different meshes.",
    )
    ap.add_argument("--out", type=Path, default=Path("models/demo"), help="output folder")
    ap.add_argument("--preview", type=Path, default=None, help="also render a preview PNG here")
    args = ap.parse_args(argv)
    summary = generate_demo(args.out)
    if args.preview is not None:
        render_preview(args.preview)
    print(json.dumps(summary, indent=2))
    return 0


# --------------------------------------------------------------------------- ICT-FaceKit


def _ict_import_parser(sub: Subparsers) -> None:
    i = sub.add_parser("ict-import", help="pack an ICT-FaceKit FaceXModel/ folder into an npz")
    i.add_argument("facexmodel", type=Path)
    i.add_argument("--out", type=Path, required=True)
    i.set_defaults(run=cmd_ict_import)


def cmd_ict_import(args: argparse.Namespace) -> None:
    """Pack an ICT-FaceKit clone (or its FaceXModel/) into OUT (.npz), say what was imported."""
    from .characters.ict_import import facexmodel_folder, import_facekit, save_packed

    out = Path(args.out)
    src_folder = facexmodel_folder(Path(args.facexmodel))
    if out.suffix.lower() != ".npz":
        raise FaceretError(f"{out}: the output must be an .npz file")
    _guard([(src_folder, f"the ICT-FaceKit folder {src_folder}")], [(out, "packed .npz")])
    arrays = import_facekit(src_folder)
    save_packed(out, arrays)
    print(
        f"{out}: {arrays['neutral'].shape[0]} face vertices, {arrays['quads'].shape[0]} quads, "
        f"{arrays['identity_names'].size} identity modes, "
        f"{arrays['expression_names'].size} expression modes, "
        f"{arrays['landmarks68'].size} landmarks"
    )


def _landmark_figure_parser(sub: Subparsers) -> None:
    f = sub.add_parser("landmark-figure", help="picture of the 88 landmarks on the ICT neutral")
    f.add_argument("npz", type=Path, help="ict_face.npz")
    f.add_argument("--out", type=Path, default=Path("docs/landmarks88.png"))
    f.set_defaults(run=cmd_landmark_figure)


def cmd_landmark_figure(args: argparse.Namespace) -> None:
    from .characters.ict_import import load_packed  # one-line errors for a missing or bad file
    from .core.landmarks import LandmarkFile
    from .pictures.figures import landmark_figure

    npz = Path(args.npz)
    _guard([(npz, f"the input {npz}")], [(args.out, "figure")])
    ict = load_packed(npz)
    positions = ict["neutral"].astype(np.float32)
    lm = LandmarkFile(indices=ict["landmarks68"].tolist()).landmarks88(positions, str(npz))
    triangles = ict["triangles"].astype(np.int64)
    landmark_figure(positions, triangles, lm, Path(args.out), "ICT-FaceKit neutral")
    print(f"wrote {args.out}")


def _make_ict_parser(sub: Subparsers) -> None:
    mi = sub.add_parser(
        "make-ict", help="build an ICT-FaceKit character (GLB rig + landmarks) or a named pair"
    )
    mi.add_argument("--npz", type=Path, default=DEFAULT_NPZ, help="ict_face.npz")
    mi.add_argument("--identity-seed", type=int, help="identity coefficients ~ N(0, 1) from it")
    mi.add_argument("--identity", help="explicit identity coefficients c0,c1,... (rest 0)")
    mi.add_argument("--area", choices=AREAS, default="narrow")
    mi.add_argument("--stylise", help="presets: wide-mouth,big-eyes,long-chin[=amount]")
    mi.add_argument(
        "--expression-style",
        help="per-shape changes: wide-jaw,high-smile,strong-blink,big-brows[=amount]",
    )
    mi.add_argument("--floating-pieces", action="store_true", help="add brow strips and eye lines")
    mi.add_argument("--vertices", type=int, help="re-mesh (decimate) to this vertex count")
    mi.add_argument("--seed", type=int, help="re-mesh seed (another topology)")
    mi.add_argument("--pair", choices=sorted(PAIRS), help="write a named pair into --out DIR")
    mi.add_argument("--figure", type=Path, help="also write a PNG of the rig")
    mi.add_argument("--quiet", action="store_true", help="no progress bar")
    mi.add_argument("--out", type=Path, required=True, help="DIR/NAME (with --pair: DIR)")
    mi.set_defaults(run=cmd_make_ict)


def cmd_make_ict(args: argparse.Namespace) -> None:
    """One character, or a named pair with `--pair`."""
    from .characters.ict import (
        build_character,
        describe,
        output_paths,
        render_character,
        write_character,
    )
    from .characters.ict_import import load_packed

    npz = Path(args.npz)
    arrays = load_packed(npz)
    progress = not getattr(args, "quiet", False)
    jobs = _ict_jobs(args)
    for name, spec, out in jobs:
        glb, lm = output_paths(out)
        _guard([(npz, f"the input {npz}")], [(glb, "character GLB"), (lm, "landmark file")])
        character = build_character(arrays, spec, source=str(npz), progress=progress)
        write_character(character, out)
        print(describe(name, character))
        print(f"  wrote {glb} and {lm}")
        if args.figure is not None:
            figure = Path(args.figure)
            if len(jobs) > 1:
                figure = figure.with_name(f"{figure.stem}_{name}{figure.suffix or '.png'}")
            render_character(character, figure, title=name)
            print(f"  wrote {figure}")


def _ict_jobs(args: argparse.Namespace) -> list[tuple[str, CharacterSpec, Path]]:
    """(name, spec, output) of each character `make-ict` builds."""
    from .characters.expression_style import parse_expression_style
    from .characters.ict import parse_identity
    from .characters.stylise import parse_stylise

    if args.pair is not None:
        if args.pair not in PAIRS:
            raise FaceretError(f"--pair: '{args.pair}' is not one of {', '.join(PAIRS)}")
        return [(name, spec, Path(args.out) / name) for name, spec in PAIRS[args.pair]]
    if args.identity is None and args.identity_seed is None:
        raise FaceretError("make-ict: give --identity-seed N, --identity c0,c1,... or --pair")
    spec = CharacterSpec(
        identity_seed=args.identity_seed,
        identity=parse_identity(args.identity) if args.identity is not None else None,
        area=args.area,
        stylise=tuple(parse_stylise(args.stylise)) if args.stylise else (),
        vertices=args.vertices,
        seed=args.seed,
        expression_style=(
            tuple(parse_expression_style(args.expression_style))
            if getattr(args, "expression_style", None)
            else ()
        ),
        floating_pieces=bool(getattr(args, "floating_pieces", False)),
    )
    return [(Path(args.out).name.removesuffix(".glb"), spec, Path(args.out))]


# --------------------------------------------------------------------------- landmarks


def _landmarks_parser(sub: Subparsers) -> None:
    la = sub.add_parser("landmarks", help="place the 68 ibug landmarks on a face, no clicks")
    la.add_argument("mesh", type=Path, help="the face (.glb/.gltf/.fbx/.obj)")
    la.add_argument("--part", help="the face's part, material or glTF mesh name")
    la.add_argument("-o", "--out", type=Path, required=True, help="the landmark file to write")
    la.add_argument("--picture", type=Path, help="also a PNG: front and side with the 68")
    la.add_argument("--up", help="the mesh's up axis: --up=+z, --up=-y... (default +y, glTF's)")
    la.add_argument("--forward", help="the axis the face looks along (default +z, glTF's)")
    la.add_argument("--template", type=Path, help="another template .npz (make-template)")
    la.set_defaults(run=cmd_landmarks)


def cmd_landmarks(args: argparse.Namespace) -> None:
    """`faceret-train landmarks MESH [--part NAME] -o L.json [--picture L.png]`."""
    from .characters.landmarks_auto import Template, place_landmarks, write_placement

    mesh_path = Path(args.mesh)
    out = Path(args.out)
    picture = Path(args.picture) if args.picture is not None else None
    inputs = [mesh_path] + ([Path(args.template)] if args.template else [])
    _guard(
        [(p, f"the input {p}") for p in inputs],
        [(out, "landmark file"), (picture, "--picture PNG")],
    )
    mesh = load_mesh(mesh_path)
    template = Template.load(args.template) if args.template else None
    t0 = time.perf_counter()
    try:
        placement = place_landmarks(
            mesh, part=args.part, up=args.up, forward=args.forward, template=template
        )
    except FaceretError as e:
        if str(e).startswith(f"{mesh_path}:"):
            raise
        raise FaceretError(f"{mesh_path}: {e}") from None
    except (np.linalg.LinAlgError, RuntimeError, ValueError, IndexError) as e:
        if template is None:
            raise
        # a template that loads but cannot be registered (degenerate, inconsistent)
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise FaceretError(f"{args.template}: the template cannot be fitted ({first})") from None
    seconds = time.perf_counter() - t0
    if placement.orientation_note:
        print(placement.orientation_note)
    if placement.dropped_components:
        print(
            f"left out {placement.dropped_components} small separate piece(s) of the mesh "
            "(eyes, teeth, brow strips...): landmarks go on the face surface"
        )
    write_placement(mesh, placement, out, picture, inputs, f"{mesh_path.name}: 68 landmarks")
    print(f"{mesh_path}: 68 landmarks placed in {seconds:.1f} s; {placement.summary()}")
    if placement.poor:
        print(
            "warning: the template did not fit this mesh well; check the landmarks (e.g. "
            f"faceret view ... --edit-landmarks source --source-landmarks {out}) or try "
            "--part/--up/--forward",
            file=sys.stderr,
        )
    print(f"wrote {out}" + (f" and {picture}" if picture is not None else ""))


def _make_template_parser(sub: Subparsers) -> None:
    mt = sub.add_parser("make-template", help="the landmark template from ICT-FaceKit")
    mt.add_argument("--npz", type=Path, default=DEFAULT_NPZ, help="ict_face.npz")
    mt.add_argument("--vertices", type=int, default=TEMPLATE_VERTICES)
    mt.add_argument("--out", type=Path, default=DEFAULT_TEMPLATE)
    mt.set_defaults(run=cmd_make_template)


def cmd_make_template(args: argparse.Namespace) -> None:
    from .characters.landmarks_auto import make_template

    out = Path(args.out)
    _guard([(args.npz, f"the input {args.npz}")], [(out, "template")])
    template, kept = make_template(args.npz, args.vertices)
    template.save(out, kept)
    print(
        f"{out}: {len(template.positions)} vertices, {len(template.triangles)} triangles, "
        f"68 landmarks ({out.stat().st_size / 1024:.0f} KiB)"
    )


def _landmarks_eval_parser(sub: Subparsers) -> None:
    le = sub.add_parser("landmarks-eval", help="automatic vs true landmarks on test faces")
    le.add_argument("--npz", type=Path, help="ict_face.npz (default: ../shared's, if present)")
    le.add_argument("--pictures", type=Path, help="a folder for one picture per face")
    le.add_argument("--json", type=Path, help="write the table as JSON")
    le.set_defaults(run=cmd_landmarks_eval)


def cmd_landmarks_eval(args: argparse.Namespace) -> None:
    """The automatic landmarks against the true ones on each test face, as a table."""
    from .characters.landmarks_eval import demo_faces, ict_faces

    sources: list[Callable[[], Iterator[Face]]] = [demo_faces]
    npz = Path(args.npz) if args.npz is not None else DEFAULT_NPZ
    _guard([(npz, f"the input {npz}")], [(args.json, "--json table")])
    if npz.is_file():
        sources.append(lambda: ict_faces(npz))
    elif args.npz is not None:
        raise FaceretError(f"{npz}: no such file")
    else:
        print(f"({npz} not found: ICT-FaceKit faces skipped)")
    print(
        f"{'face':<40} {'verts':>6} {'mean mm':>8} {'max mm':>7} {'inner mean':>10} "
        f"{'inner max':>9} {'resid %':>7} {'match %':>7} {'bend %':>6} {'s':>5}"
    )
    rows = [row for source in sources for row in _landmarks_eval_rows(source(), args.pictures)]
    if rows:
        mean = np.mean([r["mean_mm"] for r in rows])
        inner = np.mean([r["inner_mean_mm"] for r in rows])
        print(f"{'average over the faces':<40} {'':>6} {mean:>8.2f} {'':>7} {inner:>10.2f}")
    if args.json is not None:
        write_text_atomic(Path(args.json), json.dumps(rows, indent=1) + "\n")
        print(f"wrote {args.json}")


def _landmarks_eval_rows(faces: Iterator[Face], pictures: Path | None) -> Iterator[dict[str, Any]]:
    """Each face's row, printed as it is measured (and its picture into `pictures`)."""
    from .characters.landmarks_auto import landmark_picture
    from .characters.landmarks_eval import evaluate_face

    for face in faces:
        row = evaluate_face(face)
        placement = row.pop("_placement")
        print(
            f"{row['face']:<40} {row['vertices']:>6} {row['mean_mm']:>8.2f} "
            f"{row['max_mm']:>7.2f} {row['inner_mean_mm']:>10.2f} {row['inner_max_mm']:>9.2f} "
            f"{100 * row['residual']:>7.2f} {100 * row['matched']:>7.0f} "
            f"{100 * row['bend']:>6.1f} {row['seconds']:>5.1f}"
            + (f"  {row['orientation']}" if row["orientation"] else "")
        )
        if pictures is not None:
            slug = "".join(c if c.isalnum() else "_" for c in face.name).strip("_")
            positions = face.mesh.positions.astype(np.float64) @ placement.rotation.T
            landmark_picture(
                positions,
                face.mesh.triangles,
                placement.indices,
                Path(pictures) / f"{slug}.png",
                f"{face.name}: automatic (blue) vs true (green)",
                truth=face.truth,
            )
        yield row


# --------------------------------------------------------------------------- avatars


def _make_avatar_parser(sub: Subparsers) -> None:
    av = sub.add_parser(
        "make-avatar", help="a procedural multi-mesh, skinned, metre-sized avatar around a face"
    )
    av.add_argument("--out", type=Path, required=True, help="folder for avatar.glb / avatar.gltf")
    av.add_argument("--face", type=Path, help="the face (GLB with morph targets; default: demo B)")
    av.add_argument("--face-scale", type=float, default=0.01, help="metres per face unit")
    av.set_defaults(run=cmd_make_avatar)


def _gltf_files(path: Path | None) -> list[Path]:
    """A glTF file and the files beside it its buffers and images name (what reading it
    reads); none for None."""
    from .core.jsonfile import read_json

    if path is None:
        return []
    files = [Path(path)]
    if Path(path).suffix.lower() == ".gltf" and Path(path).is_file():
        doc = read_json(path, "a glTF file")
        named = [*doc.get("buffers", []), *doc.get("images", [])] if isinstance(doc, dict) else []
        for entry in named:
            uri = entry.get("uri") if isinstance(entry, dict) else None
            if isinstance(uri, str) and not uri.lower().startswith("data:"):
                files.append(Path(path).parent / urllib.parse.unquote(uri))
    return files


def cmd_make_avatar(args: argparse.Namespace) -> None:
    from .characters.avatar import AVATAR_FILES, make_avatar
    from .core.gltf import load_gltf

    out = Path(args.out)
    _guard(
        [(p, f"the face {p}") for p in _gltf_files(args.face)],
        [(out / name, "avatar file") for name in AVATAR_FILES],
    )
    face = load_gltf(args.face)[0] if args.face is not None else None
    summary = make_avatar(out, face, args.face_scale)
    for name, size in summary["files"].items():
        print(f"wrote {out / name} ({size} bytes)")
    print(
        f"meshes: {', '.join(summary['meshes'])}; the face ({summary['face_vertices']} vertices, "
        f"{len(summary['face_targets'])} targets: {', '.join(summary['face_targets'])})"
    )


# --------------------------------------------------------------------------- fit, export, eval

_ANIMS = "Live Link Face .csv, glTF weight animations or OBJ-sequence folders"


def _fit_parser(sub: Subparsers) -> None:
    ft = sub.add_parser("fit", help="train a retargeting model, export its bundle")
    ft.add_argument("--source", type=Path, required=True, help="character A's rig (.glb/.fbx/.obj)")
    ft.add_argument(
        "--source-landmarks", type=Path, help="A's landmark file (default: placed for you)"
    )
    ft.add_argument("--source-anim", type=Path, nargs="+", required=True, help=_ANIMS)
    ft.add_argument("--target", type=Path, required=True, help="character B's rig")
    ft.add_argument(
        "--target-landmarks", type=Path, help="B's landmark file (default: placed for you)"
    )
    ft.add_argument("--target-anim", type=Path, nargs="+", required=True, help=_ANIMS)
    for role in ("source", "target"):
        ft.add_argument(
            f"--{role}-part",
            action="append",
            metavar="NAME",
            help=f"the {role} character is this part of its file: a glTF mesh or node, an OBJ "
            "object or group, or a material (repeatable); default: the mesh with the morph "
            "targets",
        )
    ft.add_argument("--out", type=Path, required=True, help="the bundle folder, models/NAME")
    ft.add_argument(
        "--config",
        default=DEFAULT_METHOD,
        choices=METHOD_NAMES,
        help="anchored (default): landmark-anchored decoders, closed form; gcn: the paper's "
        "graph convolutions on the anchored latent; paper: the paper's GCN as published",
    )
    ft.add_argument(
        "--align",
        choices=ALIGNMENTS,
        help="anchored, gcn: how A's latent codes are mapped to B's (default: auto: through "
        "the two rigs' shape pairs when both characters have morph targets, else moments)",
    )
    ft.add_argument(
        "--match",
        choices=MATCHES,
        help="--align rig/auto: how the rigs' shapes are paired (default: auto: by name where "
        "both rigs name a shape and its motion agrees, by motion elsewhere)",
    )
    ft.add_argument(
        "--pairing",
        choices=PAIRINGS,
        help="shapes paired by motion: soft (default: a shape of either rig that the sum of a "
        "few of the other's explains clearly better than any one, with that sum; the rest one "
        "to one) or one-to-one",
    )
    ft.add_argument("--iterations", type=int, help="generator steps (default: the config's)")
    ft.add_argument("--frames", type=int, help="frames per character, largest deformation")
    ft.add_argument("--seed", type=int, help="random seed (default: the config's)")
    ft.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    ft.add_argument("--threads", type=int, help="CPU threads per process")
    ft.add_argument("--resume", action="store_true", help="continue OUT/checkpoint.pt")
    ft.add_argument(
        "--checkpoint-every",
        type=int,
        metavar="N",
        help="paper: write OUT/checkpoint.pt every N iterations (default 500; also on resume)",
    )
    ft.add_argument("--no-export", action="store_true", help="train only, no bundle")
    ft.add_argument("--quiet", action="store_true", help="no progress bar")
    ft.set_defaults(run=cmd_fit)


def cmd_fit(args: argparse.Namespace) -> None:
    """`fit`: the method's configuration from the options, both characters (their landmarks
    placed when not given), the fit, then the bundle of the checkpoint it returns."""
    # OpenMP workers that sleep instead of spinning: on a busy machine spinning threads
    # slow training several times (read when torch loads, so set before importing it)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    # the methods and the exporter import torch (4-5 s): only the training commands load them
    from .bundle.export import export_bundle
    from .checkpoint import CHECKPOINT_NAME
    from .methods.base import FitJob, FitOptions
    from .methods.registry import METHODS

    method = METHODS[args.config]
    options = FitOptions(
        iterations=args.iterations,
        frames=args.frames,
        seed=args.seed,
        align=args.align,
        match=args.match,
        pairing=args.pairing,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        device=args.device,
        threads=args.threads,
        world_size=int(os.environ.get("WORLD_SIZE", "1")),
    )
    config = method.configure(options)
    source, target = _characters_of(args)
    job = FitJob(
        source=source,
        source_anims=list(args.source_anim),
        target=target,
        target_anims=list(args.target_anim),
        out_dir=args.out,
        options=options,
        progress=not args.quiet,
        warn=lambda text: print(f"warning: {text}", file=sys.stderr),
    )
    try:
        fitted = method.fit(job, config)
        if fitted.state is not None and not args.no_export:
            export_bundle(fitted.state, args.out, fitted.training)
    except KeyboardInterrupt:
        if not method.resumable:
            raise
        print(
            f"\ninterrupted: {Path(args.out) / CHECKPOINT_NAME} holds the run so far; "
            "continue it with the same command and --resume",
            file=sys.stderr,
        )
        raise SystemExit(130) from None
    for line in fitted.lines:
        print(line)


def _characters_of(args: argparse.Namespace) -> tuple[Character, Character]:
    """Both characters of the command line, after checking no output would overwrite an input."""
    from .characters.landmarks_auto import landmarks_for_fit  # scipy
    from .methods.base import check_outputs_spare_inputs

    inputs = [args.source, args.source_landmarks, args.target, args.target_landmarks]
    inputs += list(args.source_anim) + list(args.target_anim)
    inputs = [p for p in inputs if p is not None]
    check_outputs_spare_inputs(Path(args.out), inputs)
    check_writable_folder(Path(args.out))  # before the data are loaded and the fit runs
    parts = {
        "source": getattr(args, "source_part", None),
        "target": getattr(args, "target_part", None),
    }
    landmarks = {}
    for side in ("source", "target"):
        given = getattr(args, f"{side}_landmarks")
        if given is None:  # placed for you, written into OUT for checking in the viewer
            given = landmarks_for_fit(
                side, getattr(args, side), Path(args.out), parts[side], inputs
            )
        landmarks[side] = given
    source = load_character(
        "source", args.source, landmarks["source"], parts["source"], "--source-part"
    )
    target = load_character(
        "target", args.target, landmarks["target"], parts["target"], "--target-part"
    )
    if int(os.environ.get("RANK", "0")) == 0:
        for character in (source, target):
            print(f"{character.name}: {character.part_description}")
    return source, target


def _export_parser(sub: Subparsers) -> None:
    ex = sub.add_parser("export", help="write the model bundle of a training checkpoint")
    ex.add_argument("checkpoint", type=Path)
    ex.add_argument("--out", type=Path, required=True, help="bundle folder")
    ex.set_defaults(run=cmd_export)


def cmd_export(args: argparse.Namespace) -> None:
    from .core.files import open_regular

    if Path(args.checkpoint).exists():  # a FIFO or device is refused before torch loads
        open_regular(args.checkpoint).close()
    from .bundle.export import export_bundle  # torch, as fit
    from .bundle.format import bundle_file_names
    from .methods.registry import load_checkpoint

    _guard(
        [(args.checkpoint, f"the checkpoint {args.checkpoint}")],
        [(Path(args.out) / name, "bundle file") for name in bundle_file_names()],
    )
    state = load_checkpoint(args.checkpoint)
    try:
        path = export_bundle(state, args.out)
    except FaceretError:
        raise
    except (RuntimeError, KeyError, ValueError, TypeError, OverflowError, IndexError) as e:
        # what the checks did not catch fails while the graph is built from the checkpoint's
        # tensors (a mis-shaped one): the checkpoint's problem, in one line
        raise FaceretError(
            f"{args.checkpoint}: not a usable faceret checkpoint ({type(e).__name__}: "
            f"{_first_line(e)})"
        ) from None
    print(f"wrote the bundle {path} (iteration {state['iteration']})")


def _eval_parser(sub: Subparsers) -> None:
    p = sub.add_parser("eval", help="evaluate a bundle against ground truth")
    p.add_argument("bundle", type=Path, help="the bundle folder (models/NAME)")
    p.add_argument("--source-anim", type=Path, required=True, help="the test performance of A")
    p.add_argument("--source-rig", type=Path, help="A's rig (default: the bundle's a_rest.glb)")
    p.add_argument("--target-rig", type=Path, help="B's rig (default: the bundle's b_rest.glb)")
    p.add_argument(
        "--target-gt", type=Path, help="B's ground-truth animation (default: the same weights)"
    )
    p.add_argument(
        "--units",
        choices=sorted(UNIT_SCALE),
        help="the target mesh's unit (default: the bundle's, else read off the face's size)",
    )
    p.add_argument("--json", type=Path, help="output JSON (default: BUNDLE/eval_NAME.json)")
    p.add_argument("--figure", type=Path, help="output PNG (default: BUNDLE/eval_NAME.png)")
    p.add_argument("--figure-frames", type=int, default=4)
    p.add_argument(
        "--no-manifest", action="store_true", help="do not write the metrics into faceret.json"
    )
    p.set_defaults(run=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> None:
    """The bundle against ground truth: a JSON and a picture beside it, the metrics into its
    manifest (unless --no-manifest), the table printed."""
    from .bundle.evaluate import evaluate, format_table
    from .bundle.read import bundle_members, read_manifest
    from .bundle.write import update_metrics

    stem = args.source_anim.stem if not args.source_anim.is_dir() else args.source_anim.name
    out_json = args.json or args.bundle / f"eval_{stem}.json"
    out_png = args.figure or args.bundle / f"eval_{stem}.png"
    inputs: list[Named] = [(p, f"the bundle's {p.name}") for p in bundle_members(args.bundle)]
    for p, what in [
        (args.source_anim, "--source-anim"),
        (args.source_rig, "--source-rig"),
        (args.target_rig, "--target-rig"),
        (args.target_gt, "--target-gt"),
    ]:
        inputs.append((p, f"the {what} {p}"))
    _guard(inputs, [(out_json, "evaluation JSON"), (out_png, "evaluation figure")])
    result = evaluate(
        args.bundle,
        args.source_anim,
        source_rig=args.source_rig,
        target_rig=args.target_rig,
        target_gt=args.target_gt,
        units=args.units,
        figure=out_png,
        figure_frames=args.figure_frames,
    )
    write_text_atomic(out_json, json.dumps(result, indent=2) + "\n")
    if not args.no_manifest:
        metrics = read_manifest(args.bundle).get("metrics") or {}
        metrics[stem] = result
        update_metrics(args.bundle, metrics)
    print(format_table(result))
    print(f"wrote {out_json} and {out_png}")


# --------------------------------------------------------------------------- main

# the subcommands in the order `--help` lists them
PARSERS = (
    _tables_parser,
    _demo_parser,
    _vectors_parser,
    _ict_import_parser,
    _landmark_figure_parser,
    _make_ict_parser,
    _landmarks_parser,
    _make_template_parser,
    _landmarks_eval_parser,
    _fit_parser,
    _eval_parser,
    _make_avatar_parser,
    _export_parser,
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="faceret-train", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    for add in PARSERS:
        add(sub)
    return p


def _first_line(e: BaseException) -> str:
    """An exception's message cut to its first line (torch's run to dozens)."""
    lines = str(e).strip().splitlines()
    return lines[0] + (" …" if len(lines) > 1 else "") if lines else type(e).__name__


def _fail(message: str, code: int) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(code)


def main(argv: list[str] | None = None) -> None:
    """Run a subcommand; every failure is one line on stderr, `error: <file>: <problem>`, and
    exit status 1 (2 for a bug: FACERET_DEBUG=1 then shows the traceback)."""
    args = build_parser().parse_args(argv)
    try:
        args.run(args)
    except FaceretError as e:
        _fail(str(e), 1)
    except KeyboardInterrupt:
        _fail("interrupted", 130)
    # the safety net: the readers name their files and problems; these are what slipped past
    except OSError as e:
        if os.environ.get("FACERET_DEBUG"):
            raise
        where = f"{e.filename}: " if e.filename else ""
        _fail(f"{where}{e.strerror or e}", 1)
    except MemoryError:
        _fail("out of memory (is an input far larger than it should be?)", 1)
    except Exception as e:  # noqa: BLE001 - a bug, but still one line for the user
        if os.environ.get("FACERET_DEBUG"):
            raise
        _fail(
            f"unexpected {type(e).__name__}: {_first_line(e)} (a bug in faceret-train; "
            "FACERET_DEBUG=1 shows where)",
            2,
        )
