//! Criterion benchmarks of the executor on the shapes of a bundle graph, per stage: decoding
//! a model file (the demo bundle's), and one frame through a compiled plan of the two kinds of
//! step a bundle graph's time goes to: a graph convolution over a neighbour table (fused into
//! a sparse product) and a dense product of the frame with a weight matrix (the
//! matrix-multiply kernel).
//!
//! ```sh
//! cargo bench -p faceret-native --bench executor
//! ```
//! Whole bundles are timed by `cargo bench -p faceret --bench engine` and `faceret bench`.

#[path = "../tests/support/onnx_writer.rs"]
mod onnx_writer;

use std::collections::HashMap;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use faceret_native::{Model, Plan, Tensor, PLAN_BUDGET};
use onnx_writer::{attribute, graph_model, node, tensor, AttrValue, Stored};

/// The demo bundle's characters have 3.3k vertices.
const VERTICES: usize = 3300;
/// Neighbours per vertex of the convolution's table.
const NEIGHBOURS: usize = 8;
/// Outputs of the dense product (a latent code's width).
const LATENT: usize = 64;

/// `y = ReduceSum(Mul(Gather(x, idx, axis 1), w), axis 2)`: the graph convolution of
/// docs/bundle.md over a ring of neighbours, which the plan fuses into one sparse product.
fn convolution_model() -> Vec<u8> {
    let v = VERTICES as i64;
    let k = NEIGHBOURS as i64;
    let idx: Vec<i64> = (0..v * k).map(|e| (e / k + e % k) % v).collect();
    let nodes = [
        node(
            "Gather",
            "nbr",
            &["x", "idx"],
            &["g"],
            vec![attribute("axis", AttrValue::Int(1))],
        ),
        node("Mul", "w", &["g", "wt"], &["gw"], vec![]),
        node(
            "ReduceSum",
            "conv",
            &["gw", "ax"],
            &["y"],
            vec![attribute("keepdims", AttrValue::Int(0))],
        ),
    ];
    let weights = vec![1.0 / k as f32; (v * k) as usize];
    let inits = [
        tensor("idx", &[v, k], 7, Stored::Ints(&idx)),
        tensor("wt", &[v, k, 1], 1, Stored::Floats(&weights)),
        tensor("ax", &[1], 7, Stored::Ints(&[2])),
    ];
    graph_model(&nodes, &inits, &["x"], &["y"])
}

/// `y = MatMul(x, W)`: a frame's coordinates, flattened, times a dense weight matrix.
fn dense_model() -> Vec<u8> {
    let rows = (VERTICES * 3) as i64;
    let weights: Vec<f32> = (0..rows * LATENT as i64)
        .map(|i| ((i % 13) as f32 - 6.0) * 1e-3)
        .collect();
    let nodes = [node("MatMul", "dense", &["x", "W"], &["y"], vec![])];
    let inits = [tensor(
        "W",
        &[rows, LATENT as i64],
        1,
        Stored::Floats(&weights),
    )];
    graph_model(&nodes, &inits, &["x"], &["y"])
}

/// A plan of `bytes` for one frame input of `shape`, and its output's length.
fn plan_for(bytes: &[u8], shape: Vec<usize>) -> (Plan, usize) {
    let model = Model::from_bytes(bytes).expect("the benchmark's model decodes");
    let consts: HashMap<String, Tensor> = model.initializers().iter().cloned().collect();
    let n = shape.iter().product();
    let input = Tensor::f32(shape, vec![0.0; n]).expect("a frame tensor");
    let plan = Plan::compile(
        &model,
        &consts,
        vec![("x".into(), input)],
        &["y"],
        PLAN_BUDGET,
    )
    .expect("the benchmark's model compiles");
    let out = plan.output(0).map_or(0, Tensor::len);
    (plan, out)
}

fn frame_through(c: &mut Criterion, name: &str, bytes: &[u8], shape: Vec<usize>) {
    let (mut plan, out_len) = plan_for(bytes, shape.clone());
    let frame: Vec<f32> = (0..shape.iter().product::<usize>())
        .map(|i| (i % 7) as f32 * 0.01)
        .collect();
    let mut out = vec![0.0f32; out_len];
    c.bench_function(name, |b| {
        b.iter(|| plan.run_f32(&frame, &mut out).expect("the plan runs"))
    });
}

fn executor(c: &mut Criterion) {
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo/model.onnx");
    if let Ok(bytes) = std::fs::read(&demo) {
        c.bench_function("decode models/demo/model.onnx", |b| {
            b.iter(|| Model::from_bytes(&bytes).expect("the demo model decodes"))
        });
    }
    frame_through(
        c,
        "graph convolution, 3300 vertices × 8 neighbours (fused), one frame",
        &convolution_model(),
        vec![1, VERTICES, 3],
    );
    frame_through(
        c,
        "dense product 9900 × 64, one frame",
        &dense_model(),
        vec![1, VERTICES * 3],
    );
}

criterion_group!(benches, executor);
criterion_main!(benches);
