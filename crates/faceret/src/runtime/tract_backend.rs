//! The pure-Rust backend: tract-onnx (cargo feature `tract`).
//!
//! The graph is pruned to the one output of the direction, every input gets a concrete shape
//! (the frame count stays symbolic for batches, is 1 for the per-frame plan) and is optimised by
//! tract once per plan. Table tensors are made once and shared by every run. tract runs on one
//! thread and allocates its tensors per run.

use std::path::PathBuf;

use std::collections::HashMap;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::dims;
use tract_onnx::tract_hir::infer::{DimFact, GenericFactoid, InferenceModelExt};

use super::{backend_error, Backend, Engine, GraphSpec};
use crate::bundle::input_names;
use crate::error::{Error, Result};

pub(crate) struct TractEngine {
    model: PathBuf,
    /// The graph with input facts set except the frame count (kept for the batch plan).
    base: Option<InferenceModel>,
    frame_state: TypedSimpleState,
    batch_plan: Option<Arc<TypedRunnableModel>>,
    /// One value per graph input, in the graph's input order; `frames_at` is replaced per run.
    inputs: Vec<TValue>,
    frames_at: usize,
    v_in: usize,
    v_out: usize,
    input_name: String,
    output_name: String,
}

impl TractEngine {
    pub fn open(spec: &GraphSpec<'_>) -> Result<TractEngine> {
        let path = spec.model;
        let err =
            |what: &'static str| move |e: TractError| tract_error(path, what, format!("{e:#}"));
        let mut model = tract_onnx::onnx()
            .model_for_path(path)
            .map_err(err("tract cannot read the model"))?;
        let input_name = spec.input_name();
        let output_name = spec.output_name();
        let v_in = spec.vertices(spec.input);
        let v_out = spec.vertices(spec.input.other());

        // Inputs by name, in the graph's order.
        let names: Vec<String> = model
            .input_outlets()
            .map_err(err("tract: no inputs"))?
            .iter()
            .map(|o| model.node(o.node).name.clone())
            .collect();
        for name in input_names() {
            if !names.contains(&name) {
                return Err(Error::format(
                    path,
                    format!("the graph has no input '{name}' (docs/bundle.md)"),
                ));
            }
        }
        let mut values: Vec<Option<TValue>> = vec![None; names.len()];
        let mut facts: Vec<InferenceFact> = vec![InferenceFact::default(); names.len()];
        let slot = |n: &str| names.iter().position(|x| x == n);
        for feeds in spec.feeds {
            for (name, shape, data) in feeds.int_inputs() {
                let t = Tensor::from_shape(&shape, data).map_err(err("tract: a table tensor"))?;
                let ix = slot(&name).ok_or_else(|| missing(path, &name))?;
                facts[ix] = i64::fact(&shape).into();
                values[ix] = Some(t.into_tvalue());
            }
            for (name, shape, data) in feeds.float_inputs() {
                let t = Tensor::from_shape(&shape, data).map_err(err("tract: a table tensor"))?;
                let ix = slot(&name).ok_or_else(|| missing(path, &name))?;
                facts[ix] = f32::fact(&shape).into();
                values[ix] = Some(t.into_tvalue());
            }
        }
        // The other direction's vertices: one frame of zeros; its branch is pruned away.
        let other = spec.input.other();
        let v_other = spec.vertices(other);
        let other_ix =
            slot(&format!("{}_vertices", other.key())).ok_or_else(|| missing(path, "vertices"))?;
        facts[other_ix] = f32::fact([1, v_other, 3]).into();
        values[other_ix] = Some(
            Tensor::from_shape(&[1, v_other, 3], &vec![0.0f32; v_other * 3])
                .map_err(err("tract: a tensor"))?
                .into_tvalue(),
        );
        let frames_at = slot(&input_name).ok_or_else(|| missing(path, &input_name))?;
        values[frames_at] = Some(
            Tensor::from_shape(&[1, v_in, 3], &vec![0.0f32; v_in * 3])
                .map_err(err("tract: a tensor"))?
                .into_tvalue(),
        );
        // Declared input shapes keep their symbols (the graph's value infos use them too): the
        // symbols get the tables' sizes; the frame count stays a symbol for batches and is 1
        // for the per-frame plan. Inputs declared without a shape get the tables' shapes.
        let mut subs: HashMap<Symbol, TDim> = HashMap::new();
        let mut frame_symbol: Option<Symbol> = None;
        for ix in 0..names.len() {
            let declared = model
                .input_fact(ix)
                .map_err(err("tract: an input"))?
                .clone();
            let actual: Vec<usize> = values[ix]
                .as_ref()
                .map(|v| v.shape().to_vec())
                .unwrap_or_default();
            let dims: Vec<DimFact> = declared.shape.dims().cloned().collect();
            if dims.is_empty() && ix != frames_at {
                model
                    .set_input_fact(ix, facts[ix].clone())
                    .map_err(err("tract: an input shape"))?;
                continue;
            }
            for (d, dim) in dims.iter().enumerate() {
                if let GenericFactoid::Only(TDim::Sym(sym)) = dim {
                    if ix == frames_at && d == 0 {
                        frame_symbol = Some(sym.clone());
                    } else if let Some(&n) = actual.get(d) {
                        subs.entry(sym.clone()).or_insert(TDim::Val(n as i64));
                    }
                }
            }
        }
        if frame_symbol.is_none() {
            let f = model.symbols.sym("F");
            model
                .set_input_fact(frames_at, f32::fact(dims!(f.clone(), v_in, 3)).into())
                .map_err(err("tract: the input shape"))?;
            frame_symbol = Some(f);
        }
        model
            .select_outputs_by_name([output_name.as_str()])
            .map_err(err("tract: the output"))?;
        model
            .set_symbols(&subs)
            .map_err(err("tract: the input shapes"))?;

        let mut frame_model = model.clone();
        if let Some(f) = &frame_symbol {
            frame_model
                .set_symbols(&HashMap::from([(f.clone(), TDim::Val(1))]))
                .map_err(err("tract: the input shape"))?;
        }
        let frame_plan = frame_model
            .into_optimized()
            .map_err(err("tract cannot optimise the model"))?
            .into_runnable()
            .map_err(err("tract cannot plan the model"))?;
        let frame_state = frame_plan.spawn().map_err(err("tract: a run state"))?;
        let inputs = values
            .into_iter()
            .map(|v| v.unwrap_or_else(|| Tensor::from(0.0f32).into_tvalue()))
            .collect();
        Ok(TractEngine {
            model: path.to_path_buf(),
            base: Some(model),
            frame_state,
            batch_plan: None,
            inputs,
            frames_at,
            v_in,
            v_out,
            input_name,
            output_name,
        })
    }

    fn batch_plan(&mut self) -> Result<Arc<TypedRunnableModel>> {
        if let Some(p) = &self.batch_plan {
            return Ok(p.clone());
        }
        let path = self.model.clone();
        let path = path.as_path();
        let err =
            |what: &'static str| move |e: TractError| tract_error(path, what, format!("{e:#}"));
        let model = self.base.take().ok_or_else(|| {
            tract_error(path, "tract", "the batch plan could not be built earlier")
        })?;
        let plan = model
            .into_optimized()
            .map_err(err("tract cannot optimise the model for batches"))?
            .into_runnable()
            .map_err(err("tract cannot plan the model"))?;
        self.batch_plan = Some(plan.clone());
        Ok(plan)
    }

    fn run_with(&mut self, frames: usize, input: &[f32], output: &mut [f32]) -> Result<()> {
        let x = Tensor::from_shape(&[frames, self.v_in, 3], input)
            .map_err(|e| tract_error(&self.model, "tract: the input", format!("{e:#}")))?;
        self.inputs[self.frames_at] = x.into_tvalue();
        let inputs: TVec<TValue> = self.inputs.iter().cloned().collect();
        let result = if frames == 1 {
            self.frame_state.run(inputs)
        } else {
            let plan = self.batch_plan()?;
            plan.run(inputs)
        }
        .map_err(|e| {
            tract_error(
                &self.model,
                "tract failed to run the model",
                format!("{e:#}"),
            )
        })?;
        let out = result
            .first()
            .ok_or_else(|| tract_error(&self.model, "tract gave no output", &self.output_name))?;
        let view = out
            .try_as_plain_ram()
            .and_then(|v| v.as_slice::<f32>().map(|s| s.to_vec()))
            .map_err(|e| tract_error(&self.model, "tract: the output", format!("{e:#}")))?;
        if view.len() != output.len() {
            return Err(tract_error(
                &self.model,
                &format!("'{}' has the wrong shape", self.output_name),
                format!("{:?}, expected [{frames}, {}, 3]", out.shape(), self.v_out),
            ));
        }
        output.copy_from_slice(&view);
        Ok(())
    }
}

fn tract_error(path: &std::path::Path, what: &str, e: impl std::fmt::Display) -> Error {
    backend_error(Backend::Tract, path, what, e)
}

fn missing(path: &std::path::Path, name: &str) -> Error {
    Error::format(
        path,
        format!("the graph has no input '{name}' (docs/bundle.md)"),
    )
}

impl Engine for TractEngine {
    fn run_batch(&mut self, frames: usize, input: &[f32], output: &mut [f32]) -> Result<()> {
        self.run_with(frames, input, output)
    }

    fn run_frame(&mut self, input: &[f32], output: &mut [f32]) -> Result<()> {
        self.run_with(1, input, output)
    }

    fn describe(&self) -> String {
        format!(
            "tract backend (tract-onnx 0.23, pure Rust, 1 thread), {} → {}",
            self.input_name, self.output_name
        )
    }
}
