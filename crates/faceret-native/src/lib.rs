//! faceret's own pure-Rust executor for bundle graphs: the `native` backend of `faceret`.
//!
//! A bundle graph is small (about a hundred nodes per direction) and its tables are fixed for
//! a bundle, so instead of interpreting it op by op like a general runtime, the executor
//! reads the model once (`onnx`, a bounds-checked protobuf reader), decodes every node into
//! a typed operator ([`Model`], `ops`: an unknown operator is refused at load with its name
//! and the node's), then compiles it once per input shape ([`Plan`]): prunes what the wanted
//! outputs do not need, folds everything that does not depend on the dynamic inputs (a
//! bundle's tables are constants here), and fuses each graph convolution (`Gather` / `Mul` /
//! `ReduceSum` over a neighbour table) and each product with a mostly-zero constant matrix
//! (the landmark pooling) into one sparse product (`sparse`). What remains runs on buffers
//! sized by a dry run, with no allocation and no lookup by name per run.
//!
//! The crate knows ONNX and its operators, not bundles: which inputs a bundle graph has and
//! which tables feed them is `faceret::bundle`'s, and `faceret::runtime::native` is the
//! adapter that feeds a bundle's tables in, runs one direction per frame and turns a
//! [`NativeError`] into `faceret::Error` naming the model file.
//!
//! No model makes it panic: shapes are checked products with a size limit
//! ([`tensor::MAX_BYTES`]), stored data is checked against its dimensions, indices against
//! what they index, and compiling holds at most the memory it is allowed
//! (`fuzz/fuzz_targets/native_onnx.rs` and `tests/hardening.rs` check it).
//!
//! Modules, bottom up (none imports one above it): [`error`] and `operators` (the operator
//! table, which the error messages list); [`tensor`]; `gemm` and `sparse` (the kernels);
//! `onnx` (the file); `ops` (the operators); `model`; `plan`.

pub mod error;
mod gemm;
mod model;
mod onnx;
mod operators;
mod ops;
mod plan;
mod sparse;
pub mod tensor;

use std::collections::HashMap;

pub use error::{NativeError, NativeResult};
pub use model::Model;
pub use plan::Plan;
pub use tensor::{DType, Data, Tensor};

/// The most bytes of buffers a plan may hold while compiling, unless its caller allows less:
/// what `faceret` allows a bundle's plan (a batch of 64 frames of the paper graph on 3.3k
/// vertices needs 360 MiB); more is refused rather than allocated.
pub const PLAN_BUDGET: usize = 8 << 30;

/// The operators the executor runs, sorted.
pub fn operators() -> impl Iterator<Item = &'static str> {
    operators::OPERATORS.iter().map(|(name, ..)| *name)
}

/// Runs an ONNX model's bytes on named inputs and returns every graph output, as the
/// executor computes them: `consts` are folded while compiling, `dynamic` inputs are given as
/// zeros to the dry run and then with their values to a run (the per-frame path). For
/// operator tests against onnxruntime (`tests/ops.rs`); not a general ONNX runtime (see
/// [`operators`]).
pub fn evaluate(
    bytes: &[u8],
    consts: Vec<(String, Tensor)>,
    dynamic: Vec<(String, Tensor)>,
) -> NativeResult<Vec<(String, Tensor)>> {
    let model = Model::from_bytes(bytes)?;
    let mut all: HashMap<String, Tensor> = model.initializers.iter().cloned().collect();
    all.extend(consts);
    let examples = dynamic
        .iter()
        .map(|(n, t)| Ok((n.clone(), Tensor::zeros(t.dtype(), t.shape())?)))
        .collect::<NativeResult<Vec<_>>>()?;
    let outputs: Vec<&str> = model.outputs.iter().map(String::as_str).collect();
    let mut plan = Plan::compile(&model, &all, examples, &outputs, PLAN_BUDGET)?;
    for (i, (_, t)) in dynamic.iter().enumerate() {
        plan.set_input(i, t)?;
    }
    plan.run()?;
    Ok(outputs
        .iter()
        .enumerate()
        .filter_map(|(i, n)| Some((n.to_string(), plan.output(i)?.clone())))
        .collect())
}
