#!/usr/bin/env bash
# The whole test suite: Rust format, lints and tests, then Python lints and tests.
# Run scripts/setup.sh once first. Each step prints how long it took, and pytest lists its
# slowest tests, so a slow run shows where the time went.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${FACERET_VENV:-.venv}"
STARTED=$SECONDS
# faceret finds ONNX Runtime and the demo bundle beside the program only (never in the current
# folder). With CARGO_TARGET_DIR outside the checkout (.ci/run) the test programs are not in
# it, so name this checkout's explicitly.
if [ -z "${ORT_DYLIB_PATH:-}" ] && ls .faceret/lib/*onnxruntime.* >/dev/null 2>&1; then
    export ORT_DYLIB_PATH="$PWD/.faceret/lib"
fi
export FACERET_MODELS="${FACERET_MODELS:-$PWD/models}"

# `step NAME COMMAND...`: runs COMMAND and prints how long it took.
step() {
    local name=$1 t0=$SECONDS
    shift
    echo "== $name"
    "$@"
    echo "== $name: $((SECONDS - t0)) s"
}

step "cargo fmt --check" cargo fmt --all -- --check
step "cargo clippy -D warnings" cargo clippy --workspace --all-targets --quiet -- -D warnings
step "cargo test" cargo test --workspace --quiet
# The Python suite cross-checks against the Rust CLI (tables on the ICT face). cargo test has
# just built it for the CLI's own tests: use that one. (`cargo build -p faceret-cli` would
# build it again, for 40 s cold: the workspace's tests unify other features of shared crates.)
FACERET_BIN="$(cargo metadata --format-version 1 --no-deps \
    | "$VENV/bin/python" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/debug/faceret"
[ -x "$FACERET_BIN" ] || step "cargo build (the CLI for pytest)" cargo build --quiet -p faceret-cli
export FACERET_BIN
# The trainer runs the faceret library through its Python binding: rebuild it, so pytest tests
# this checkout's Rust (when nothing changed, cargo has nothing to do and pip repackages).
step "the Python binding (crates/faceret-py)" "$VENV/bin/pip" install --quiet \
    --disable-pip-version-check --no-compile ./crates/faceret-py
ruff_checks() { "$VENV/bin/ruff" check python && "$VENV/bin/ruff" format --check python; }
step "ruff" ruff_checks
step "pytest" "$VENV/bin/python" -m pytest -q --durations=15 python/tests
echo "tests: $((SECONDS - STARTED)) s"
