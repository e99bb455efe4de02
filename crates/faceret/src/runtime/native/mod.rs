//! The native backend: the adapter between a bundle and `faceret-native`, faceret's own
//! pure-Rust executor (the reading, compiling and running of the graph are that crate's).
//!
//! Here is what knows the bundle: the graph's interface (docs/bundle.md: both characters'
//! vertices in, `b_from_a` and `a_from_b` out) and its tables, fed as constants so that the
//! executor folds them; one direction per engine, with a plan per frame count; and the
//! conversion of the executor's [`NativeError`] into the crate's [`Error`] naming the model
//! file (`to_error`). [`check_model_bytes`] runs arbitrary model bytes as a bundle would (for
//! tests and the fuzz target `fuzz/fuzz_targets/native_onnx.rs`); bundles run through
//! [`crate::Retargeter`].

mod check;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use faceret_native::{tensor, Model, NativeError, NativeResult, Plan, Tensor, PLAN_BUDGET};

use super::{Backend, Engine, GraphSpec};
use crate::bundle::{input_names, Side, TableFeeds};
use crate::error::{Error, Result};
pub use check::{
    check_model_bytes, check_model_bytes_with, synthetic_feeds, ModelCheck, CHECKED_MODEL,
    CHECK_MAX_VERTICES,
};

/// Plans kept for batch sizes other than 1 (most recently used first).
const CACHED_PLANS: usize = 4;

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
        check_interface(model)?;
        let mut consts: HashMap<String, Tensor> = model.initializers().iter().cloned().collect();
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

/// The graph has every input and output of the bundle interface (docs/bundle.md).
fn check_interface(model: &Model) -> NativeResult<()> {
    for name in input_names() {
        if !model.has_input(&name) {
            return Err(NativeError::graph(format!(
                "the graph has no input '{name}' (docs/bundle.md); its inputs are {}",
                model.input_names().collect::<Vec<_>>().join(", ")
            )));
        }
    }
    for name in ["b_from_a", "a_from_b"] {
        if !model.outputs().iter().any(|o| o == name) {
            return Err(NativeError::graph(format!(
                "the graph has no output '{name}' (docs/bundle.md)"
            )));
        }
    }
    Ok(())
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
        let frame_plan = direction.compile(&model, 1, PLAN_BUDGET).map_err(cannot)?;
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
                .compile(&self.model, frames, PLAN_BUDGET)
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
            self.frame_plan.fused(),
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
