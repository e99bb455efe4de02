//! The native backend: faceret's own pure-Rust executor for bundle graphs.
//!
//! A bundle graph is small (about a hundred nodes per direction) and its tables are fixed for
//! a bundle, so instead of interpreting it op by op like a general runtime, the backend
//! reads the model once ([`onnx`], a bounds-checked protobuf reader), decodes every node into
//! a typed operator ([`model`], [`ops`]: an unknown operator is refused at load with its name
//! and the node's), then compiles it once per frame count ([`plan`]): prunes the other
//! direction, folds everything that does not depend on frame data (the tables are constants
//! here), and fuses each graph convolution (`Gather` / `Mul` / `ReduceSum` over a neighbour
//! table) and each product with the landmark pooling matrix into one sparse product
//! ([`sparse`]). What remains runs on buffers sized by a dry run, with no allocation and no
//! lookup by name per frame.
//!
//! No model makes it panic: shapes are checked products with a size limit
//! ([`tensor::MAX_BYTES`]), stored data is checked against its dimensions, indices against
//! what they index, and compiling holds a bounded amount of memory. The public items here
//! ([`check_model_bytes`], [`evaluate`], [`Tensor`]) exist for tests and fuzzing
//! (`fuzz/fuzz_targets/native_onnx.rs`); bundles run through [`crate::Retargeter`].

pub mod error;
pub(crate) mod gemm;
pub(crate) mod model;
pub(crate) mod onnx;
pub(crate) mod ops;
pub(crate) mod plan;
pub(crate) mod sparse;
pub mod tensor;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::{Backend, Engine, GraphSpec};
use crate::bundle::{input_names, Side, TableFeeds};
use crate::error::{Error, Result};
pub use error::{NativeError, NativeResult};
use model::Model;
use plan::Plan;
pub use tensor::{DType, Data, Tensor};

/// Plans kept for batch sizes other than 1 (most recently used first).
const CACHED_PLANS: usize = 4;

/// Buffers a bundle's plan may hold while compiling (a batch of 64 frames of the paper
/// graph on 3.3k vertices needs 360 MiB); more is refused rather than allocated.
const ENGINE_BUDGET: usize = 8 << 30;

/// The same for [`check_model_bytes`], which runs on arbitrary bytes.
const CHECK_BUDGET: usize = 1 << 30;

/// The operators the native backend runs, sorted.
pub fn operators() -> impl Iterator<Item = &'static str> {
    ops::OPERATORS.iter().map(|(name, ..)| *name)
}

/// One direction of a bundle graph, ready to compile plans for.
struct Direction {
    consts: HashMap<String, Tensor>,
    input_name: String,
    output_name: String,
    v_in: usize,
    v_out: usize,
}

impl Direction {
    /// Checks the bundle interface and gathers the constants of `input`'s direction: the
    /// initializers, both characters' tables, the other character's vertices as 0 frames.
    fn new(model: &Model, feeds: [&TableFeeds; 2], input: Side) -> NativeResult<Self> {
        for name in input_names() {
            if !model.has_input(&name) {
                return Err(NativeError::graph(format!(
                    "the graph has no input '{name}' (docs/bundle.md); its inputs are {}",
                    model
                        .inputs
                        .iter()
                        .map(|i| i.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
        }
        for name in ["b_from_a", "a_from_b"] {
            if !model.outputs.iter().any(|o| o == name) {
                return Err(NativeError::graph(format!(
                    "the graph has no output '{name}' (docs/bundle.md)"
                )));
            }
        }
        let mut consts: HashMap<String, Tensor> = model.initializers.iter().cloned().collect();
        let table = |e: NativeError| e.within("a table tensor");
        for f in feeds {
            for (name, shape, data) in f.int_inputs() {
                consts.insert(name, Tensor::i64(shape, data.to_vec()).map_err(table)?);
            }
            for (name, shape, data) in f.float_inputs() {
                consts.insert(name, Tensor::f32(shape, data.to_vec()).map_err(table)?);
            }
        }
        let vertices = |side: Side| match side {
            Side::A => feeds[0].vertex_count,
            Side::B => feeds[1].vertex_count,
        };
        let other = input.other();
        consts.insert(
            format!("{}_vertices", other.key()),
            Tensor::f32(vec![0, vertices(other), 3], Vec::new()).map_err(table)?,
        );
        Ok(Direction {
            consts,
            input_name: format!("{}_vertices", input.key()),
            output_name: format!("{}_from_{}", other.key(), input.key()),
            v_in: vertices(input),
            v_out: vertices(other),
        })
    }

    fn compile(&self, model: &Model, frames: usize, budget: usize) -> NativeResult<Plan> {
        let shape = vec![frames, self.v_in, 3];
        let n = tensor::element_count(&shape)?;
        let input = Tensor::f32(shape, vec![0.0; n])?;
        Plan::compile(
            model,
            &self.consts,
            vec![(self.input_name.clone(), input)],
            &[&self.output_name],
            budget,
        )
    }
}

pub(crate) struct NativeEngine {
    path: PathBuf,
    model: Model,
    direction: Direction,
    frame_plan: Plan,
    /// Plans for other frame counts, most recently used first.
    plans: Vec<(usize, Plan)>,
}

impl NativeEngine {
    pub fn open(spec: &GraphSpec<'_>) -> Result<NativeEngine> {
        let path = spec.model;
        let bytes = crate::files::read_regular(path, crate::files::MAX_FILE_BYTES)?;
        let model = Model::from_bytes(&bytes).map_err(|e| to_error(path, Stage::Read, e))?;
        let cannot = |e| to_error(path, Stage::Compile, e);
        let direction = Direction::new(&model, spec.feeds, spec.input).map_err(cannot)?;
        let frame_plan = direction
            .compile(&model, 1, ENGINE_BUDGET)
            .map_err(cannot)?;
        Ok(NativeEngine {
            path: path.to_path_buf(),
            model,
            direction,
            frame_plan,
            plans: Vec::new(),
        })
    }

    fn plan_for(&mut self, frames: usize) -> Result<&mut Plan> {
        if let Some(i) = self.plans.iter().position(|p| p.0 == frames) {
            let p = self.plans.remove(i);
            self.plans.insert(0, p);
        } else {
            let p = self
                .direction
                .compile(&self.model, frames, ENGINE_BUDGET)
                .map_err(|e| to_error(&self.path, Stage::Compile, e))?;
            self.plans.insert(0, (frames, p));
            self.plans.truncate(CACHED_PLANS);
        }
        Ok(&mut self.plans[0].1)
    }
}

impl Engine for NativeEngine {
    fn run_batch(&mut self, frames: usize, input: &[f32], output: &mut [f32]) -> Result<()> {
        if frames == 1 {
            return self.run_frame(input, output);
        }
        let path = self.path.clone();
        self.plan_for(frames)?
            .run_f32(input, output)
            .map_err(|e| to_error(&path, Stage::Run, e))
    }

    fn run_frame(&mut self, input: &[f32], output: &mut [f32]) -> Result<()> {
        self.frame_plan
            .run_f32(input, output)
            .map_err(|e| to_error(&self.path, Stage::Run, e))
    }

    fn describe(&self) -> String {
        format!(
            "native backend (pure Rust, 1 thread; {} steps, {} fused sparse products), {} → {}",
            self.frame_plan.steps(),
            self.frame_plan.fused,
            self.direction.input_name,
            self.direction.output_name
        )
    }
}

/// What the native backend was doing when it failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    /// Reading and decoding the model file.
    Read,
    /// Compiling a plan for the bundle's tables.
    Compile,
    /// Running a compiled plan.
    Run,
}

/// The crate's error for a native-backend problem with the model at `model`: an operator or a
/// form the backend does not run is [`Error::UnsupportedModel`] (with the operator and the
/// node), a failure of a compiled plan [`Error::Runtime`], anything else about the model is
/// [`Error::Format`] of the model file.
fn to_error(model: &Path, stage: Stage, e: NativeError) -> Error {
    let what = match stage {
        Stage::Read => "the native backend cannot read this model",
        Stage::Compile => "the native backend cannot run this model",
        Stage::Run => "the native backend failed",
    };
    let message = format!("{what}: {e}");
    if e.is_unsupported() {
        let operator = match e.root() {
            NativeError::UnsupportedOperator { operator } => Some(operator.clone()),
            _ => None,
        };
        return Error::UnsupportedModel {
            backend: Backend::Native,
            model: model.to_path_buf(),
            operator,
            node: e.node().map(str::to_string),
            message,
        };
    }
    match stage {
        Stage::Run => Error::Runtime {
            backend: Backend::Native,
            model: model.to_path_buf(),
            message,
        },
        Stage::Read | Stage::Compile => Error::format(model, message),
    }
}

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
    let mut vertices = [16usize; 2];
    for (v, name) in vertices.iter_mut().zip(["a_vertices", "b_vertices"]) {
        let declared = match model.input_dims(name).and_then(|d| d.get(1)) {
            Some(Some(d)) => Some(*d),
            _ => guess_vertices(&model, name),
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
    let a = synthetic_feeds(Side::A, vertices[0]);
    let b = synthetic_feeds(Side::B, vertices[1]);
    check_model(&model, [&a, &b])
}

/// What [`check_model_bytes`] and [`evaluate`] name in errors, having no file.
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
        nodes: model.nodes.len(),
        operators: model.operators(),
        vertices: [feeds[0].vertex_count, feeds[1].vertex_count],
        steps,
    })
}

/// The vertex count of a model whose frame input `name` has a symbolic vertex dimension:
/// the rows of a `[V, 3]` initializer it is combined with elementwise (the per-vertex
/// standardisation every bundle graph begins with).
fn guess_vertices(model: &Model, name: &str) -> Option<i64> {
    let inits: HashMap<&str, &Tensor> = model
        .initializers
        .iter()
        .map(|(n, t)| (n.as_str(), t))
        .collect();
    model
        .nodes
        .iter()
        .filter(|n| matches!(n.op, ops::Op::Binary(_)) && n.inputs.iter().any(|i| i == name))
        .flat_map(|n| n.inputs.iter())
        .filter_map(|i| inits.get(i.as_str()))
        .find_map(|t| match t.shape() {
            [.., v, 3] => i64::try_from(*v).ok(),
            _ => None,
        })
}

/// Runs an ONNX model's bytes on named inputs and returns every graph output, as the
/// native backend computes them: `consts` are folded while compiling, `dynamic` inputs are
/// given as zeros to the dry run and then with their values to a run (the per-frame path).
/// For operator tests against onnxruntime (`crates/faceret/tests/native_ops.rs`); not a
/// general ONNX runtime (see [`operators`]).
pub fn evaluate(
    bytes: &[u8],
    consts: Vec<(String, Tensor)>,
    dynamic: Vec<(String, Tensor)>,
) -> Result<Vec<(String, Tensor)>> {
    let model = Model::from_bytes(bytes).map_err(|e| checked(Stage::Read, e))?;
    let compile = |e| checked(Stage::Compile, e);
    let mut all: HashMap<String, Tensor> = model.initializers.iter().cloned().collect();
    all.extend(consts);
    let examples = dynamic
        .iter()
        .map(|(n, t)| Ok((n.clone(), Tensor::zeros(t.dtype(), t.shape())?)))
        .collect::<NativeResult<Vec<_>>>()
        .map_err(compile)?;
    let outputs: Vec<&str> = model.outputs.iter().map(String::as_str).collect();
    let mut plan =
        Plan::compile(&model, &all, examples, &outputs, ENGINE_BUDGET).map_err(compile)?;
    let run = |e| checked(Stage::Run, e);
    for (i, (_, t)) in dynamic.iter().enumerate() {
        plan.set_input(i, t).map_err(run)?;
    }
    plan.run().map_err(run)?;
    Ok(outputs
        .iter()
        .enumerate()
        .filter_map(|(i, n)| Some((n.to_string(), plan.output(i)?.clone())))
        .collect())
}
