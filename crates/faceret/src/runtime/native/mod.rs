//! The native backend: faceret's own pure-Rust executor for bundle graphs.
//!
//! A bundle graph is small (about a hundred nodes per direction) and its tables are fixed for
//! a bundle, so instead of interpreting it op by op like a general runtime, the backend
//! compiles it once per frame count ([`plan`]): prunes the other direction, folds everything
//! that does not depend on frame data (the tables are constants here), and fuses each graph
//! convolution (`Gather` / `Mul` / `ReduceSum` over a neighbour table) and each product with
//! the landmark pooling matrix into one sparse product. What remains runs on buffers sized
//! by a dry run, with no allocation per frame. It supports the ONNX operators such exports use
//! ([`ops`]); a graph with others is refused at load with the operator's name.

pub(crate) mod gemm;
pub(crate) mod onnx;
pub(crate) mod ops;
pub(crate) mod plan;
pub(crate) mod tensor;

use std::collections::HashMap;
use std::path::PathBuf;

use super::{model_error, Engine, GraphSpec};
use crate::bundle::input_names;
use crate::error::{Error, Result};
use plan::Plan;
use tensor::Tensor;

/// Plans kept for batch sizes other than 1 (most recently used first).
const CACHED_PLANS: usize = 4;

pub(crate) struct NativeEngine {
    model: PathBuf,
    graph: onnx::Graph,
    consts: HashMap<String, Tensor>,
    input_name: String,
    output_name: String,
    v_in: usize,
    v_out: usize,
    frame_plan: Plan,
    plans: Vec<Plan>,
}

impl NativeEngine {
    pub fn open(spec: &GraphSpec<'_>) -> Result<NativeEngine> {
        let path = spec.model;
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let model = onnx::parse_model(&bytes)
            .map_err(|e| model_error(path, "not a readable ONNX model", e))?;
        let graph = model.graph;
        for name in input_names() {
            if !graph.inputs.contains(&name) {
                return Err(Error::format(
                    path,
                    format!(
                        "the graph has no input '{name}' (docs/bundle.md); its inputs are {}",
                        graph.inputs.join(", ")
                    ),
                ));
            }
        }
        for name in ["b_from_a", "a_from_b"] {
            if !graph.outputs.iter().any(|o| o == name) {
                return Err(Error::format(
                    path,
                    format!("the graph has no output '{name}' (docs/bundle.md)"),
                ));
            }
        }
        let mut consts: HashMap<String, Tensor> = graph.initializers.iter().cloned().collect();
        let table = |e: String| model_error(path, "a table tensor", e);
        for feeds in spec.feeds {
            for (name, shape, data) in feeds.int_inputs() {
                consts.insert(name, Tensor::i64(shape, data.to_vec()).map_err(table)?);
            }
            for (name, shape, data) in feeds.float_inputs() {
                consts.insert(name, Tensor::f32(shape, data.to_vec()).map_err(table)?);
            }
        }
        let other = spec.input.other();
        consts.insert(
            format!("{}_vertices", other.key()),
            Tensor::f32(vec![0, spec.vertices(other), 3], Vec::new()).map_err(table)?,
        );
        let input_name = spec.input_name();
        let output_name = spec.output_name();
        let v_in = spec.vertices(spec.input);
        let v_out = spec.vertices(other);
        let frame_plan = Plan::compile(&graph, &consts, &input_name, v_in, &output_name, 1)
            .map_err(|e| model_error(path, "the native backend cannot run this model", e))?;
        Ok(NativeEngine {
            model: path.to_path_buf(),
            graph,
            consts,
            input_name,
            output_name,
            v_in,
            v_out,
            frame_plan,
            plans: Vec::new(),
        })
    }

    fn plan_for(&mut self, frames: usize) -> Result<&mut Plan> {
        if let Some(i) = self.plans.iter().position(|p| p.frames == frames) {
            let p = self.plans.remove(i);
            self.plans.insert(0, p);
        } else {
            let p = Plan::compile(
                &self.graph,
                &self.consts,
                &self.input_name,
                self.v_in,
                &self.output_name,
                frames,
            )
            .map_err(|e| model_error(&self.model, "the native backend cannot run this model", e))?;
            self.plans.insert(0, p);
            self.plans.truncate(CACHED_PLANS);
        }
        Ok(&mut self.plans[0])
    }
}

impl Engine for NativeEngine {
    fn run_batch(&mut self, frames: usize, input: &[f32], output: &mut [f32]) -> Result<()> {
        if frames == 1 {
            return self.run_frame(input, output);
        }
        let model = self.model.clone();
        self.plan_for(frames)?
            .run(input, output)
            .map_err(|e| model_error(&model, "the native backend failed", e))
    }

    fn run_frame(&mut self, input: &[f32], output: &mut [f32]) -> Result<()> {
        debug_assert_eq!(input.len(), self.v_in * 3);
        debug_assert_eq!(output.len(), self.v_out * 3);
        self.frame_plan
            .run(input, output)
            .map_err(|e| model_error(&self.model, "the native backend failed", e))
    }

    fn describe(&self) -> String {
        format!(
            "native backend (pure Rust, 1 thread; {} steps, {} fused sparse products), {} → {}",
            self.frame_plan.steps(),
            self.frame_plan.fused,
            self.input_name,
            self.output_name
        )
    }
}
