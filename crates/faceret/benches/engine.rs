//! Criterion benchmarks of the engine: per-frame latency (`retarget_frame_into`, batch 1) and
//! throughput at batch 64 (`retarget_batch_into`), with 1 and 2 threads.
//!
//! ```sh
//! cargo bench -p faceret --bench engine
//! FACERET_BENCH_BUNDLES=/work/data/engine/bench_3264_3165,/work/data/engine/bench_ict9409 \
//!     cargo bench -p faceret --bench engine
//! ```
//! Bundles: `FACERET_BENCH_BUNDLES` (comma separated), else models/demo when it holds a bundle
//! and the untrained test fixture tests/fixtures/engine_tiny. `FACERET_BENCH_BACKEND=tract`
//! times the tract backend (with `--features tract`). `faceret bench BUNDLE` prints the same
//! numbers next to onnxruntime-python and PyTorch eager.

use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use faceret::{Backend, RetargetOptions, Retargeter};

const BATCH: usize = 64;

fn bundles() -> Vec<PathBuf> {
    // A benchmark runs from its own checkout, never shipped: the build path is the checkout's.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    if let Ok(list) = std::env::var("FACERET_BENCH_BUNDLES") {
        // cargo runs benches in the package folder: relative paths are the workspace's.
        return list
            .split(',')
            .filter(|s| !s.is_empty())
            .map(|s| {
                let p = PathBuf::from(s);
                if p.is_relative() && !p.exists() {
                    root.join(p)
                } else {
                    p
                }
            })
            .collect();
    }
    let mut out = Vec::new();
    if root.join("models/demo/faceret.json").is_file() {
        out.push(root.join("models/demo"));
    }
    out.push(root.join("tests/fixtures/engine_tiny"));
    out
}

/// Source frames: the rest shape driven by its morph targets (or waved when it has none).
fn frames(r: &Retargeter, count: usize) -> Vec<[f32; 3]> {
    let rest = &r.source().rest;
    let mut out = Vec::with_capacity(count * rest.vertex_count());
    let mut shape = Vec::new();
    for f in 0..count {
        let w: Vec<f32> = (0..rest.morph_targets.len())
            .map(|i| 0.4 + 0.4 * (f as f32 * 0.07 + i as f32 * 1.3).sin())
            .collect();
        rest.blend_into(&w, &mut shape);
        if rest.morph_targets.is_empty() {
            for (j, p) in shape.iter_mut().enumerate() {
                p[1] += 0.05 * (f as f32 * 0.05 + j as f32 * 0.01).sin();
            }
        }
        out.extend_from_slice(&shape);
    }
    out
}

fn engine(c: &mut Criterion) {
    let backend: Backend = std::env::var("FACERET_BENCH_BACKEND")
        .ok()
        .and_then(|b| b.parse().ok())
        .unwrap_or_default();
    for bundle in bundles() {
        let name = bundle
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        for threads in [1usize, 2] {
            let mut r = match Retargeter::load(
                &bundle,
                RetargetOptions {
                    backend,
                    threads,
                    max_batch: BATCH,
                    ..RetargetOptions::default()
                },
            ) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("skipping {}: {e}", bundle.display());
                    break;
                }
            };
            let (vi, vo) = (r.source_vertex_count(), r.target_vertex_count());
            let input = frames(&r, BATCH);
            let mut group = c.benchmark_group(format!("engine/{name} {vi}->{vo} {backend}"));
            group
                .sample_size(20)
                .measurement_time(Duration::from_secs(3));
            group.throughput(Throughput::Elements(1));
            let mut out = vec![[0.0f32; 3]; vo];
            let mut f = 0;
            group.bench_function(BenchmarkId::new("frame (batch 1)", threads), |b| {
                b.iter(|| {
                    f = (f + 1) % BATCH;
                    r.retarget_frame_into(&input[f * vi..(f + 1) * vi], &mut out)
                        .unwrap();
                })
            });
            group.throughput(Throughput::Elements(BATCH as u64));
            let mut out = vec![[0.0f32; 3]; BATCH * vo];
            group.bench_function(BenchmarkId::new("batch 64", threads), |b| {
                b.iter(|| r.retarget_batch_into(&input, BATCH, &mut out).unwrap())
            });
            group.finish();
        }
    }
}

criterion_group!(benches, engine);
criterion_main!(benches);
