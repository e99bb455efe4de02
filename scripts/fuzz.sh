#!/usr/bin/env bash
# Fuzz faceret's readers with cargo-fuzz (libFuzzer), each target for SECONDS (default 60):
#   bash scripts/fuzz.sh [SECONDS] [TARGET...]      # no TARGET: every target in fuzz/Cargo.toml
# Needs the nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`; this script installs
# it when missing). Runs at nice 10 with one job, so it leaves the other cores free.
# Seeds: fuzz/seeds/TARGET (committed, small); the growing corpus: fuzz/corpus/TARGET (ignored);
# a crash leaves its input in fuzz/artifacts/TARGET/ and stops with the target's exit status.
# FUZZ_EXTRA_SEEDS=DIR adds DIR/TARGET/ (big files, e.g. the demo rigs) to the seeds.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET="${1:-60}"
shift || true
if [ "$#" -gt 0 ]; then
    TARGETS=("$@")
else
    mapfile -t TARGETS < <(sed -n 's/^name = "\(.*\)"$/\1/p' fuzz/Cargo.toml | grep -v '^faceret-fuzz$')
fi
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    cargo install cargo-fuzz
fi
# its own target folder: sanitizer builds must not evict the main build's artefacts
export CARGO_TARGET_DIR="${FUZZ_TARGET_DIR:-$PWD/fuzz/target}"
# per-target input limits: big enough for the seeds, small enough to mutate quickly
max_len() {
    case "$1" in
        gltf | obj_sequence | bundle_manifest) echo 16384 ;;
        *) echo 8192 ;;
    esac
}
status=0
for t in "${TARGETS[@]}"; do
    mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
    seeds=("fuzz/seeds/$t")
    [ -d "fuzz/seeds/$t" ] || seeds=()
    if [ -n "${FUZZ_EXTRA_SEEDS:-}" ] && [ -d "$FUZZ_EXTRA_SEEDS/$t" ]; then
        seeds+=("$FUZZ_EXTRA_SEEDS/$t")
    fi
    if [ "$t" = native_onnx ]; then
        mkdir -p fuzz/corpus/native_onnx && cp models/demo/model.onnx fuzz/corpus/native_onnx/demo.onnx
    fi
    echo "== fuzz $t for ${SECONDS_PER_TARGET}s"
    if ! nice -n 10 cargo +nightly fuzz run --fuzz-dir fuzz "$t" "fuzz/corpus/$t" "${seeds[@]}" -- \
        -max_total_time="$SECONDS_PER_TARGET" -max_len="$(max_len "$t")" -timeout=10 \
        -rss_limit_mb=2048 -malloc_limit_mb=1024 -print_final_stats=1 \
        -artifact_prefix="fuzz/artifacts/$t/"; then
        echo "fuzz $t: FAILED (see fuzz/artifacts/$t/)"
        status=1
    fi
done
exit "$status"
