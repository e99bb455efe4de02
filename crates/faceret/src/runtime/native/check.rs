//! Model bytes run as a bundle would run them, with no bundle: both directions compiled with
//! tables made up for the vertex counts the model declares ([`synthetic_feeds`]), and run
//! once. For the tests and the fuzz target `native_onnx`, which feed it arbitrary bytes.

use std::path::Path;

use faceret_native::{Model, NativeError};

use super::{to_error, Direction, Stage};
use crate::bundle::{Side, TableFeeds};
use crate::error::{Error, Result};

/// The most bytes of buffers a check's plan may hold while compiling: it runs on arbitrary
/// bytes, so less than a bundle's plan may.
const CHECK_BUDGET: usize = 1 << 30;

/// What [`check_model_bytes`] found in a model that the native backend accepts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelCheck {
    pub nodes: usize,
    /// The operators it uses, sorted.
    pub operators: Vec<&'static str>,
    /// The vertex counts of characters a and b the tables were made for.
    pub vertices: [usize; 2],
    /// Plan steps of A→B and B→A (one frame).
    pub steps: [usize; 2],
}

/// The most vertices [`check_model_bytes`] makes tables for.
pub const CHECK_MAX_VERTICES: usize = 1 << 16;

/// Tables of the bundle interface's shapes for `v` vertices (rings of neighbours, regions
/// of consecutive vertices): what [`check_model_bytes`] feeds a model.
pub fn synthetic_feeds(side: Side, v: usize) -> TableFeeds {
    const K: usize = 88;
    let mesh_width = 4;
    let ring = |i: usize, s: usize, n: usize| (i + [0, 1, n - 1, 2][s]) % n;
    let assign: Vec<i64> = (0..v).map(|i| (i * K / v.max(1)) as i64).collect();
    let mut region = [0usize; K];
    for &r in &assign {
        region[r as usize] += 1;
    }
    TableFeeds {
        side,
        vertex_count: v,
        mesh_width,
        pooled_count: K,
        pooled_width: 3,
        mesh_nbr_idx: (0..v * mesh_width)
            .map(|e| ring(e / mesh_width, e % mesh_width, v) as i64)
            .collect(),
        mesh_nbr_w: vec![1.0 / mesh_width as f32; v * mesh_width],
        pool_w: assign
            .iter()
            .map(|&r| 1.0 / region[r as usize] as f32)
            .collect(),
        assign,
        pooled_nbr_idx: (0..K * 3).map(|e| ring(e / 3, e % 3, K) as i64).collect(),
        pooled_nbr_w: vec![1.0 / 3.0; K * 3],
    }
}

/// Reads, decodes and compiles model bytes as the native backend does a bundle's
/// `model.onnx`, both directions, with [`synthetic_feeds`] for the vertex counts the model
/// declares (or its standardisation's, or 16), and runs each direction once on a frame. Any
/// problem is the error a bundle with this model would give, said of [`CHECKED_MODEL`]; no
/// input makes it panic (the fuzz target `native_onnx` checks that).
pub fn check_model_bytes(bytes: &[u8]) -> Result<ModelCheck> {
    let model = Model::from_bytes(bytes).map_err(|e| checked(Stage::Read, e))?;
    let [a, b] = declared_vertices(&model)?;
    let a = synthetic_feeds(Side::A, a);
    let b = synthetic_feeds(Side::B, b);
    check_model(&model, [&a, &b])
}

/// The vertex counts of characters a and b that `model` declares for its frame inputs (or
/// its standardisation's, or 16), within what the checker makes tables for.
fn declared_vertices(model: &Model) -> Result<[usize; 2]> {
    let mut vertices = [16usize; 2];
    for (v, name) in vertices.iter_mut().zip(["a_vertices", "b_vertices"]) {
        let declared = match model.input_dims(name).and_then(|d| d.get(1)) {
            Some(Some(d)) => Some(*d),
            _ => model.xyz_rows_combined_with(name),
        };
        if let Some(d) = declared {
            *v = usize::try_from(d)
                .ok()
                .filter(|&d| (1..=CHECK_MAX_VERTICES).contains(&d))
                .ok_or_else(|| {
                    checked(
                        Stage::Compile,
                        NativeError::limit(format!(
                            "input '{name}' has {d} vertices (the checker takes 1 to \
                             {CHECK_MAX_VERTICES})"
                        )),
                    )
                })?;
        }
    }
    Ok(vertices)
}

/// What [`check_model_bytes`] names in errors, having no file.
pub const CHECKED_MODEL: &str = "ONNX model (native backend)";

fn checked(stage: Stage, e: NativeError) -> Error {
    to_error(Path::new(CHECKED_MODEL), stage, e)
}

/// [`check_model_bytes`] with given tables (a bundle's: `TableFeeds::new` of its
/// characters' pooling tables).
pub fn check_model_bytes_with(bytes: &[u8], a: &TableFeeds, b: &TableFeeds) -> Result<ModelCheck> {
    let model = Model::from_bytes(bytes).map_err(|e| checked(Stage::Read, e))?;
    check_model(&model, [a, b])
}

/// Compiles both directions of `model` with `feeds` and runs each once on a frame.
fn check_model(model: &Model, feeds: [&TableFeeds; 2]) -> Result<ModelCheck> {
    let mut steps = [0usize; 2];
    for (s, side) in steps.iter_mut().zip([Side::A, Side::B]) {
        let compile = |e| checked(Stage::Compile, e);
        let d = Direction::new(model, feeds, side).map_err(compile)?;
        let mut plan = d.compile(model, 1, CHECK_BUDGET).map_err(compile)?;
        let frame: Vec<f32> = (0..d.v_in * 3).map(|i| (i % 7) as f32 * 0.01).collect();
        let mut out = vec![0.0f32; d.v_out * 3];
        plan.run_f32(&frame, &mut out)
            .map_err(|e| checked(Stage::Run, e))?;
        *s = plan.steps();
    }
    Ok(ModelCheck {
        nodes: model.node_count(),
        operators: model.operators(),
        vertices: [feeds[0].vertex_count, feeds[1].vertex_count],
        steps,
    })
}
