#!/usr/bin/env bash
# Fuzzes the native backend's ONNX reader and compiler (fuzz_targets/native_onnx.rs).
#   bash fuzz/native_onnx.sh [SECONDS] [libFuzzer options...]     (default 600 s; nightly Rust
#   and `cargo install cargo-fuzz`)
# Seeds: the small shipped models committed in corpus/native_onnx/seed_*.onnx (the test
# fixture, models/demo_paper) and models/demo/model.onnx (3.2 MB: copied in, not committed;
# -max_len keeps it whole).
# Crashes land in fuzz/artifacts/native_onnx/; turn each into a test in
# crates/faceret/tests/native_hardening.rs.
set -euo pipefail
cd "$(dirname "$0")"
corpus=corpus/native_onnx
mkdir -p "$corpus"
cp ../models/demo/model.onnx "$corpus/demo_model.onnx"
seconds=${1:-600}
shift || true
unset CARGO_TARGET_DIR
exec nice -n 10 cargo +nightly fuzz run native_onnx "$corpus" -- \
    -max_total_time="$seconds" -max_len=4194304 -rss_limit_mb=4096 -timeout=60 \
    -print_final_stats=1 "$@"
