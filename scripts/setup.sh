#!/usr/bin/env bash
# Sets up everything faceret needs on a fresh machine: the Python venv with the trainer
# package and the Python binding of the faceret library it uses, the glTF validator and three.js (npm), Blender as a Python module (bpy, for the
# client tests and FBX files), the viewer's system packages (as root), and a release build of
# the `faceret` CLI. Re-running it is cheap: each step only does what is missing.
#
# The steps that do not need each other run side by side: the release build (CPU) starts
# first, and the downloads (npm, bpy) run in the background while pip installs the trainer;
# each step prints how long it took, and a failed background step prints its log.
set -euo pipefail
cd "$(dirname "$0")/.."

STARTED=$SECONDS
LOGS="$(mktemp -d)"
trap 'rm -rf "$LOGS"' EXIT
# The background steps: names and process ids, by index (no associative arrays: bash 3 too).
JOB_NAMES=()
JOB_PIDS=()

# `background NAME COMMAND...`: runs COMMAND in the background, its output in $LOGS/N.log.
background() {
    local name=$1 n=${#JOB_NAMES[@]}
    shift
    echo "== $name: started in the background"
    (
        t0=$SECONDS
        status=0
        "$@" || status=$?
        echo "$((SECONDS - t0))" >"$LOGS/$n.time"
        exit "$status"
    ) >"$LOGS/$n.log" 2>&1 &
    JOB_NAMES+=("$name")
    JOB_PIDS+=("$!")
}

# `finish N`: waits for background step N, prints its time (and its output: all of it when it
# failed); returns its status.
finish() {
    local n=$1 status=0 took
    local name=${JOB_NAMES[$n]}
    wait "${JOB_PIDS[$n]}" || status=$?
    took="$(cat "$LOGS/$n.time" 2>/dev/null || echo "?")"
    if [ "$status" = 0 ]; then
        { grep -v '^$' "$LOGS/$n.log" || true; } | sed "s/^/   /"
        echo "== $name: done (${took} s)"
    else
        echo "== $name: FAILED (status $status, ${took} s); its output:" >&2
        tail -n 40 "$LOGS/$n.log" >&2
    fi
    return "$status"
}

# `timed NAME COMMAND...`: runs COMMAND here and prints how long it took.
timed() {
    local name=$1 t0=$SECONDS
    shift
    "$@"
    echo "== $name: done ($((SECONDS - t0)) s)"
}

build_cli() {
    cargo build --release --quiet -p faceret-cli
}
if [ "${FACERET_SETUP_BUILD:-1}" = "1" ]; then
    background "release build of the faceret CLI" build_cli
fi

VENV="${FACERET_VENV:-.venv}"
if command -v npm >/dev/null; then
    npm_ci() { (cd tests && npm ci --silent --no-audit --no-fund); }
    background "npm: the Khronos glTF validator and three.js (tests/node_modules)" npm_ci
else
    echo "npm not found: the glTF validator and three.js tests will be skipped" >&2
fi

# Blender, for the client tests' glTF importer (crates/faceret-cli/tests/clients.rs) and for FBX
# files (faceret_train/core/fbx.py, faceret::io::fbx): the bpy wheel (Blender 5.0 as a Python
# module; a 375 MB download, about 45 s) needs Python 3.11 and pins numpy < 2, so it gets its
# own venv beside the main one. FACERET_SETUP_BLENDER=0 skips it (the Blender checks then
# skip too, and FBX files are refused with a line saying why).
BPY_VENV="${FACERET_BPY_VENV:-$VENV-bpy}"
if [ "${FACERET_SETUP_BLENDER:-1}" = "1" ] \
    && ! "$BPY_VENV/bin/python" -c "import bpy" >/dev/null 2>&1; then
    PY311=""
    for p in python3.11 python3; do
        if command -v "$p" >/dev/null \
            && [ "$("$p" -c 'import sys; print("%d.%d" % sys.version_info[:2])')" = "3.11" ]; then
            PY311="$p"
            break
        fi
    done
    if [ -n "$PY311" ]; then
        install_bpy() {
            "$PY311" -m venv "$BPY_VENV" \
                && "$BPY_VENV/bin/pip" install --quiet --disable-pip-version-check --no-compile \
                    bpy==5.0.1
        }
        background "bpy 5.0.1 (Blender as a Python module) into $BPY_VENV" install_bpy
    else
        echo "no Python 3.11 (bpy needs it): the Blender checks will be skipped" >&2
    fi
fi

# The viewer runs under Xvfb with Mesa's software OpenGL (its screenshot test too); these are
# the packages it loads (docs/viewer.md, "Headless / CI"). Installed only as root with apt-get.
VIEWER_APT="xvfb xauth libgl1 libglx-mesa0 libgl1-mesa-dri libx11-xcb1 libxcursor1 libxi6 libxkbcommon-x11-0"
if command -v dpkg-query >/dev/null; then
    missing=""
    for p in $VIEWER_APT; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" \
            || missing="$missing $p"
    done
    if [ -n "$missing" ] && [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
        # Not needed by the main job (faceret run): a failure only costs the viewer's test.
        apt_viewer() {
            # shellcheck disable=SC2086
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
                $missing >/dev/null 2>&1 || { apt-get update -qq \
                && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
                    $missing >/dev/null; }
        }
        background "apt: Xvfb and Mesa for the viewer:$missing" apt_viewer
    elif [ -n "$missing" ]; then
        echo "the viewer needs:$missing (sudo apt-get install$missing); its Xvfb test will skip" >&2
    fi
fi

if [ ! -x "$VENV/bin/python" ]; then
    echo "== creating the Python venv in $VENV"
    python3 -m venv "$VENV"
fi
# --no-compile: pip would byte-compile every installed module (torch's 10,000 files: about
# 30 s of CPU); Python compiles the few a run imports when it first imports them.
echo "== installing the faceret_train package (python/) and its dev tools"
timed "pip install" "$VENV/bin/pip" install --quiet --disable-pip-version-check --no-compile \
    -e "python[dev]"

# The trainer reads files and computes landmarks, pooling tables and face parts with the faceret
# library itself, through its Python binding (crates/faceret-py: pyo3, built by maturin in
# release into the workspace's target folder). cargo builds one thing at a time there, so this
# waits for the CLI's release build when it runs; re-running only repackages (cargo has
# nothing to do).
timed "the faceret library's Python binding (crates/faceret-py)" "$VENV/bin/pip" install \
    --quiet --disable-pip-version-check --no-compile ./crates/faceret-py

# The Rust engine loads ONNX Runtime at run time (ort's load-dynamic): the shared library of the
# PyPI wheel onnxruntime==1.31.1, copied to .faceret/lib/, where faceret looks for it
# (docs/cli.md, "The ONNX Runtime library"). From the venv's onnxruntime when it is that
# version, else from the wheel.
ORT_VERSION=1.31.1
if [ "$(cat .faceret/lib/VERSION 2>/dev/null)" != "$ORT_VERSION" ] \
    || ! ls .faceret/lib/*onnxruntime.* >/dev/null 2>&1; then
    echo "== placing ONNX Runtime $ORT_VERSION for the engine (.faceret/lib)"
    t0=$SECONDS
    mkdir -p .faceret/lib
    echo '*' > .faceret/.gitignore
    "$VENV/bin/python" - "$ORT_VERSION" "$VENV/bin/pip" <<'PY'
import glob, os, shutil, subprocess, sys, tempfile, zipfile
version, pip = sys.argv[1], sys.argv[2]
name = {"darwin": "libonnxruntime.dylib", "win32": "onnxruntime.dll"}.get(sys.platform, "libonnxruntime.so")
dest = os.path.join(".faceret", "lib", name)
def is_lib(n):
    b = os.path.basename(n)
    return b.startswith(name.split(".")[0] + ".") and "providers" not in b
try:
    import onnxruntime
    found = [p for p in glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "*")) if is_lib(p)]
    ok = onnxruntime.__version__ == version and found
except ImportError:
    ok = False
if ok:
    shutil.copyfile(sorted(found)[-1], dest + ".tmp")
else:
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([pip, "download", "--quiet", "--no-deps", "--only-binary=:all:", "-d", tmp, f"onnxruntime=={version}"], check=True)
        wheel = glob.glob(os.path.join(tmp, "onnxruntime-*.whl"))[0]
        with zipfile.ZipFile(wheel) as z:
            member = sorted(m for m in z.namelist() if m.startswith("onnxruntime/capi/") and is_lib(m))[-1]
            with z.open(member) as src, open(dest + ".tmp", "wb") as out:
                shutil.copyfileobj(src, out)
os.replace(dest + ".tmp", dest)
PY
    echo "$ORT_VERSION" > .faceret/lib/VERSION
    echo "== ONNX Runtime: done ($((SECONDS - t0)) s)"
fi

# Wait for the background steps. The release build must succeed; npm, bpy and apt only
# enable optional checks, so their failure is reported and the setup goes on.
status=0
for n in "${!JOB_NAMES[@]}"; do
    case "${JOB_NAMES[$n]}" in
        "release build"*)
            if finish "$n"; then
                echo "the CLI is $(cargo metadata --format-version 1 --no-deps \
                    | "$VENV/bin/python" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/release/faceret"
            else
                status=1
            fi
            ;;
        *) finish "$n" || echo "   (optional: the checks that need it will skip)" >&2 ;;
    esac
done
echo "setup: $((SECONDS - STARTED)) s"
exit "$status"
