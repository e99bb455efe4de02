//! Foundation benchmarks: pooling tables for a 10k-vertex mesh (goal < 20 ms) and loading a
//! 9.4k-vertex GLB rig with 53 morph targets (goal < 50 ms).
//! Run: cargo bench -p faceret --bench foundation

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use faceret::landmarks::LandmarkFile;
use faceret::tables::PoolingTables;
use faceret::{Mesh, MorphTarget};

/// A curved n×n grid (two triangles per cell), face-sized in centimetres.
fn curved_grid(n: usize) -> Mesh {
    let positions = (0..n * n)
        .map(|i| {
            let (x, y) = (
                (i % n) as f32 / n as f32 - 0.5,
                (i / n) as f32 / n as f32 - 0.5,
            );
            [15.0 * x, 22.0 * y, -8.0 * (x * x + y * y)]
        })
        .collect();
    let mut triangles = Vec::with_capacity(2 * (n - 1) * (n - 1));
    for r in 0..n - 1 {
        for c in 0..n - 1 {
            let (a, b) = ((r * n + c) as u32, (r * n + c + 1) as u32);
            let (d, e) = (a + n as u32, b + n as u32);
            triangles.push([a, b, e]);
            triangles.push([a, e, d]);
        }
    }
    Mesh {
        positions,
        triangles,
        ..Mesh::default()
    }
}

/// 68 landmark vertices spread over the grid, deterministic.
fn spread_landmarks(vertex_count: usize) -> LandmarkFile {
    let step = vertex_count / 71;
    LandmarkFile::new((1..=68).map(|i| (i * step) as u32).collect(), None)
}

fn tables_10k(c: &mut Criterion) {
    let mesh = curved_grid(100);
    let lm = spread_landmarks(mesh.vertex_count());
    c.bench_function("tables/10k vertices (88 landmarks + all tables)", |b| {
        b.iter(|| {
            let l88 = lm.landmarks88(&mesh.positions, "bench").unwrap();
            black_box(PoolingTables::compute(&mesh.positions, &mesh.edges(), &l88).unwrap())
        })
    });
}

fn glb_rig_load(c: &mut Criterion) {
    let mut mesh = curved_grid(97); // 9409 vertices, like the ICT face area
    mesh.morph_targets = (0..53)
        .map(|t| MorphTarget {
            name: format!("shape{t}"),
            deltas: (0..mesh.vertex_count())
                .map(|v| {
                    [
                        ((v + t) % 7) as f32 * 0.01,
                        0.0,
                        ((v * t) % 5) as f32 * 0.01,
                    ]
                })
                .collect(),
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rig.glb");
    faceret::io::gltf_write::write_glb(&path, &mesh, &[]).unwrap();
    c.bench_function("load/9.4k-vertex GLB rig, 53 morph targets", |b| {
        b.iter(|| black_box(faceret::io::load_mesh(&path).unwrap()))
    });
}

criterion_group!(benches, tables_10k, glb_rig_load);
criterion_main!(benches);
