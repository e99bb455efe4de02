"""`faceret-train`: the trainer's command line (data preparation now; training comes next)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import NoReturn

from .core.atomic import check_writable_folder
from .core.errors import FaceretError
from .core.load import load_mesh
from .core.paths import DEFAULT_NPZ
from .data import Character, load_character
from .methods import DEFAULT_METHOD, METHOD_NAMES
from .methods.align import ALIGNMENTS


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


def cmd_demo(args: argparse.Namespace) -> None:
    from .characters.demo.geometry import generate_demo

    generate_demo(args.out)


def cmd_vectors(args: argparse.Namespace) -> None:
    from .core.vectors import main as vectors_main

    vectors_main(["--out", str(args.out)])


def cmd_ict_import(args: argparse.Namespace) -> None:
    from .characters.ict_import import import_command

    import_command(args.facexmodel, args.out)


def cmd_landmark_figure(args: argparse.Namespace) -> None:
    from .pictures.figures import ict_landmark_figure

    ict_landmark_figure(args.npz, args.out)
    print(f"wrote {args.out}")


def cmd_make_ict(args: argparse.Namespace) -> None:
    from .characters.ict import make_ict_command

    make_ict_command(args)


def cmd_landmarks(args: argparse.Namespace) -> None:
    from .characters.landmarks_auto import landmarks_command

    landmarks_command(args)


def cmd_make_template(args: argparse.Namespace) -> None:
    from .characters.landmarks_auto import make_template_command

    make_template_command(args)


def cmd_landmarks_eval(args: argparse.Namespace) -> None:
    from .characters.landmarks_eval import eval_command

    eval_command(args)


_ANIMS = "Live Link Face .csv, glTF weight animations or OBJ-sequence folders"


def cmd_fit(args: argparse.Namespace) -> None:
    """`fit`: the method's configuration from the options, both characters (their landmarks
    placed when not given), the fit, its bundle."""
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
        export=None if args.no_export else export_bundle,
        warn=lambda text: print(f"warning: {text}", file=sys.stderr),
    )
    try:
        lines = method.fit(job, config)
    except KeyboardInterrupt:
        if not method.resumable:
            raise
        print(
            f"\ninterrupted: {Path(args.out) / CHECKPOINT_NAME} holds the run so far; "
            "continue it with the same command and --resume",
            file=sys.stderr,
        )
        raise SystemExit(130) from None
    for line in lines:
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


def cmd_eval(args: argparse.Namespace) -> None:
    from .bundle.evaluate import eval_command

    eval_command(args)


def cmd_make_avatar(args: argparse.Namespace) -> None:
    from .characters.avatar import make_avatar_command

    make_avatar_command(args.out, args.face, args.face_scale)


def cmd_export(args: argparse.Namespace) -> None:
    from .bundle.export import export_bundle  # torch, as fit
    from .methods.registry import load_checkpoint

    state = load_checkpoint(args.checkpoint)
    path = export_bundle(state, args.out)
    print(f"wrote the bundle {path} (iteration {state['iteration']})")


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

    from .characters.ict import AREAS, PAIRS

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

    la = sub.add_parser("landmarks", help="place the 68 ibug landmarks on a face, no clicks")
    la.add_argument("mesh", type=Path, help="the face (.glb/.gltf/.obj)")
    la.add_argument("--part", help="the face's part, material or glTF mesh name")
    la.add_argument("-o", "--out", type=Path, required=True, help="the landmark file to write")
    la.add_argument("--picture", type=Path, help="also a PNG: front and side with the 68")
    la.add_argument("--up", help="the mesh's up axis: --up=+z, --up=-y... (default +y, glTF's)")
    la.add_argument("--forward", help="the axis the face looks along (default +z, glTF's)")
    la.add_argument("--template", type=Path, help="another template .npz (make-template)")
    la.set_defaults(run=cmd_landmarks)

    from .characters.landmarks_auto import DEFAULT_TEMPLATE, TEMPLATE_VERTICES

    mt = sub.add_parser("make-template", help="the landmark template from ICT-FaceKit")
    mt.add_argument("--npz", type=Path, default=DEFAULT_NPZ, help="ict_face.npz")
    mt.add_argument("--vertices", type=int, default=TEMPLATE_VERTICES)
    mt.add_argument("--out", type=Path, default=DEFAULT_TEMPLATE)
    mt.set_defaults(run=cmd_make_template)

    le = sub.add_parser("landmarks-eval", help="automatic vs true landmarks on test faces")
    le.add_argument("--npz", type=Path, help="ict_face.npz (default: ../shared's, if present)")
    le.add_argument("--pictures", type=Path, help="a folder for one picture per face")
    le.add_argument("--json", type=Path, help="write the table as JSON")
    le.set_defaults(run=cmd_landmarks_eval)

    ft = sub.add_parser("fit", help="train a retargeting model, export its bundle")
    ft.add_argument("--source", type=Path, required=True, help="character A's rig (.glb/.obj)")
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
        help="anchored, gcn: how A's latent codes are mapped to B's (default: moments)",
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

    from .bundle.evaluate import add_eval_arguments

    add_eval_arguments(sub.add_parser("eval", help="evaluate a bundle against ground truth"))
    sub.choices["eval"].set_defaults(run=cmd_eval)

    av = sub.add_parser(
        "make-avatar", help="a procedural multi-mesh, skinned, metre-sized avatar around a face"
    )
    av.add_argument("--out", type=Path, required=True, help="folder for avatar.glb / avatar.gltf")
    av.add_argument("--face", type=Path, help="the face (GLB with morph targets; default: demo B)")
    av.add_argument("--face-scale", type=float, default=0.01, help="metres per face unit")
    av.set_defaults(run=cmd_make_avatar)

    ex = sub.add_parser("export", help="write the model bundle of a training checkpoint")
    ex.add_argument("checkpoint", type=Path)
    ex.add_argument("--out", type=Path, required=True, help="bundle folder")
    ex.set_defaults(run=cmd_export)
    return p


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
            f"unexpected {type(e).__name__}: {e} (a bug in faceret-train; "
            "FACERET_DEBUG=1 shows where)",
            2,
        )
