#!/usr/bin/env bash
# The whole test suite: Rust format, lints and tests, then Python lints and tests.
# Run scripts/setup.sh once first.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${FACERET_VENV:-.venv}"
# faceret finds ONNX Runtime and the demo bundle beside the program only (never in the current
# folder). With CARGO_TARGET_DIR outside the checkout (.ci/run) the test programs are not in
# it, so name this checkout's explicitly.
if [ -z "${ORT_DYLIB_PATH:-}" ] && ls .faceret/lib/*onnxruntime.* >/dev/null 2>&1; then
    export ORT_DYLIB_PATH="$PWD/.faceret/lib"
fi
export FACERET_MODELS="${FACERET_MODELS:-$PWD/models}"

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy -D warnings"
cargo clippy --workspace --all-targets --quiet -- -D warnings
echo "== cargo test"
cargo test --workspace --quiet
# The Python suite cross-checks against the Rust CLI (tables on the ICT face).
cargo build --quiet -p faceret-cli
FACERET_BIN="$(cargo metadata --format-version 1 --no-deps \
    | "$VENV/bin/python" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/debug/faceret"
export FACERET_BIN
echo "== ruff"
"$VENV/bin/ruff" check python
"$VENV/bin/ruff" format --check python
echo "== pytest"
"$VENV/bin/python" -m pytest -q python/tests
