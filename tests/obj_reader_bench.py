"""Peak memory and time of the Python OBJ reader on big generated OBJ files.

    python tests/obj_reader_bench.py [--dir DIR] [--package PYTHON_DIR] [--rust FACERET_BIN]

Writes (once, into DIR, default /tmp/faceret_obj_bench) four files of about 32 MB: a 680 x 680
quad grid (`v x y z` with 9 digits, `f a b c d`), the same with `v/vt/vn` corners, 4 million
`f 1 2 3` lines and one face of 16 million corners, plus a 26,719-vertex file whose one face
uses every vertex. Each is read in a fresh process (`faceret_train.core.obj.load_obj`; for the
big polygon also `PoolingTables`), which prints its wall and CPU seconds and peak RSS.
`--package` reads with another faceret_train (e.g. an older checkout's `python/`) to compare;
`--rust` also runs `faceret inspect` (and `faceret tables` on the big polygon) of that build.
Numbers depend on the machine and its load: say what else was running.
"""

from __future__ import annotations

import argparse
import json
import random
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

READ = r"""
import resource, sys, time
t0, c0 = time.perf_counter(), time.process_time()
from faceret_train.core.obj import load_obj
mesh = load_obj(sys.argv[1])
what = f"{mesh.vertex_count} v, {mesh.triangle_count} t"
if len(sys.argv) > 2:
    from faceret_train.core.landmarks import LandmarkFile
    from faceret_train.core.tables import PoolingTables
    lm = LandmarkFile.load(sys.argv[2]).landmarks88(mesh.positions, sys.argv[2])
    try:
        PoolingTables.compute(mesh.positions, mesh.edges(), lm)
        what += ", tables"
    except Exception as e:
        what += f", tables: {type(e).__name__}: {str(e)[:70]}"
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(f"{what}; {time.perf_counter() - t0:.2f} s wall, {time.process_time() - c0:.2f} s CPU, "
      f"peak RSS {rss:.0f} MB")
"""


def write_files(d: Path) -> dict[str, Path]:
    d.mkdir(parents=True, exist_ok=True)
    files = {name: d / f"{name}.obj" for name in ("grid", "grid_vtvn", "short_faces", "giant_face")}
    files["big_polygon"] = d / "big_polygon.obj"
    rng = random.Random(0)
    if not files["grid"].exists():
        for name, n, corner in (("grid", 680, "{}"), ("grid_vtvn", 600, "{}/1/1")):
            with open(files[name], "w") as f:
                f.write("vt 0 0\nvn 0 0 1\n")
                for y in range(n):
                    f.writelines(
                        f"v {x / n:.9g} {y / n:.9g} {rng.gauss(0, 0.01):.9g}\n" for x in range(n)
                    )
                for y in range(n - 1):
                    for x in range(n - 1):
                        i = y * n + x + 1
                        c = [corner.format(k) for k in (i, i + 1, i + n + 1, i + n)]
                        f.write("f " + " ".join(c) + "\n")
        with open(files["short_faces"], "w") as f:
            f.write("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\n" * 4_000_000)
        with open(files["giant_face"], "w") as f:
            f.write("v 0 0 0\nv 1 0 0\nv 0 1 0\nf" + " 1 2 3" * 5_333_333 + "\n")
        with open(files["big_polygon"], "w") as f:
            for _ in range(26719):
                f.write(f"v {rng.random():.6f} {rng.random():.6f} {rng.random():.6f}\n")
            f.write("f " + " ".join(str(i + 1) for i in range(26719)) + "\n")
        (d / "big_polygon_landmarks.json").write_text(
            json.dumps({"scheme": "ibug68", "indices": list(range(0, 680, 10))})
        )
    return files


def child_run(cmd: list[str], env: dict[str, str]) -> str:
    t0 = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    out = r.stdout.strip() or r.stderr.strip().splitlines()[-1:] or ["?"]
    text = out if isinstance(out, str) else out[0]
    wall = time.perf_counter() - t0
    return f"{text[:160]} | {wall:.2f} s wall, {cpu:.2f} s CPU (status {r.returncode})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dir", type=Path, default=Path("/tmp/faceret_obj_bench"))
    ap.add_argument("--package", type=Path, default=REPO / "python")
    ap.add_argument("--rust", type=Path, help="a faceret CLI binary to run on the same files")
    args = ap.parse_args()
    files = write_files(args.dir)
    lm = args.dir / "big_polygon_landmarks.json"
    env = {"PYTHONPATH": str(args.package), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}
    print(f"Python reader of {args.package}")
    for name, path in files.items():
        extra = [str(lm)] if name == "big_polygon" else []
        size = path.stat().st_size / 1e6
        print(
            f"  {name} ({size:.1f} MB): "
            + child_run([sys.executable, "-c", READ, str(path), *extra], env)
        )
    if args.rust:
        print(f"Rust {args.rust} (peak RSS: /usr/bin/time -v)")
        for name, path in files.items():
            cmd = [str(args.rust), "inspect", str(path)]
            if name == "big_polygon":
                cmd = [str(args.rust), "tables", str(path), "--landmarks", str(lm)]
            r = subprocess.run(
                ["/usr/bin/time", "-v", *cmd], capture_output=True, text=True, check=False
            )
            rss = next(
                (x.split(":")[1].strip() for x in r.stderr.splitlines() if "Maximum resident" in x),
                "?",
            )
            wall = next(
                (x.split("):")[1].strip() for x in r.stderr.splitlines() if "Elapsed" in x), "?"
            )
            mb = int(rss) // 1024 if rss.isdigit() else "?"
            print(f"  {name}: status {r.returncode}, {wall} wall, peak RSS {mb} MB")


if __name__ == "__main__":
    main()
