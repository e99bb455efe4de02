#!/usr/bin/env bash
# Sets up everything faceret needs on a fresh machine: the Python venv with the trainer
# package, the glTF validator (npm), and a release build of the `faceret` CLI.
# Re-running it is cheap: each step only does what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV="${FACERET_VENV:-.venv}"
if [ ! -x "$VENV/bin/python" ]; then
    echo "== creating the Python venv in $VENV"
    python3 -m venv "$VENV"
fi
echo "== installing the faceret_train package (python/) and its dev tools"
"$VENV/bin/pip" install --quiet --disable-pip-version-check -e "python[dev]"

# The Rust engine loads ONNX Runtime at run time (ort's load-dynamic): the shared library of the
# PyPI wheel onnxruntime==1.31.1, copied to .faceret/lib/, where faceret looks for it (README,
# "Running a model"). From the venv's onnxruntime when it is that version, else from the wheel.
ORT_VERSION=1.31.1
if [ "$(cat .faceret/lib/VERSION 2>/dev/null)" != "$ORT_VERSION" ] \
    || ! ls .faceret/lib/*onnxruntime.* >/dev/null 2>&1; then
    echo "== placing ONNX Runtime $ORT_VERSION for the engine (.faceret/lib)"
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
fi

if command -v npm >/dev/null; then
    echo "== installing the Khronos glTF validator and three.js (tests/node_modules)"
    (cd tests && npm ci --silent --no-audit --no-fund)
else
    echo "npm not found: the glTF validator and three.js tests will be skipped" >&2
fi

# Blender's glTF importer for the client tests (crates/faceret-cli/tests/clients.rs): the bpy
# wheel (Blender 5.0 as a Python module; a 375 MB download, about 45 s) needs Python 3.11 and
# pins numpy < 2, so it gets its own venv beside the main one. FACERET_SETUP_BLENDER=0 skips it
# (the Blender checks then skip too).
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
        echo "== installing Blender as a Python module (bpy 5.0.1) into $BPY_VENV"
        { "$PY311" -m venv "$BPY_VENV" \
            && "$BPY_VENV/bin/pip" install --quiet --disable-pip-version-check bpy==5.0.1; } \
            || echo "bpy could not be installed: the Blender checks will be skipped" >&2
    else
        echo "no Python 3.11 (bpy needs it): the Blender checks will be skipped" >&2
    fi
fi

# The viewer runs under Xvfb with Mesa's software OpenGL (its screenshot test too); these are
# the packages it loads (README, "Viewer"). Installed only as root with apt-get.
VIEWER_APT="xvfb xauth libgl1 libglx-mesa0 libgl1-mesa-dri libx11-xcb1 libxcursor1 libxi6 libxkbcommon-x11-0"
if command -v dpkg-query >/dev/null; then
    missing=""
    for p in $VIEWER_APT; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" \
            || missing="$missing $p"
    done
    if [ -n "$missing" ] && [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
        echo "== installing Xvfb and Mesa for the viewer (apt):$missing"
        # shellcheck disable=SC2086
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing \
            >/dev/null 2>&1 || { apt-get update -qq \
            && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
                $missing >/dev/null; }
    elif [ -n "$missing" ]; then
        echo "the viewer needs:$missing (sudo apt-get install$missing); its Xvfb test will skip" >&2
    fi
fi

if [ "${FACERET_SETUP_BUILD:-1}" = "1" ]; then
    echo "== building the faceret CLI (release)"
    cargo build --release --quiet -p faceret-cli
    echo "setup done: the CLI is $(cargo metadata --format-version 1 --no-deps \
        | "$VENV/bin/python" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/release/faceret"
fi
