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

if command -v npm >/dev/null; then
    echo "== installing the Khronos glTF validator (tests/node_modules)"
    (cd tests && npm ci --silent --no-audit --no-fund)
else
    echo "npm not found: the glTF validator tests will be skipped" >&2
fi

if [ "${FACERET_SETUP_BUILD:-1}" = "1" ]; then
    echo "== building the faceret CLI (release)"
    cargo build --release --quiet -p faceret-cli
    echo "setup done: the CLI is $(cargo metadata --format-version 1 --no-deps \
        | "$VENV/bin/python" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/release/faceret"
fi
