//! The typed model: an ONNX graph whose nodes are decoded once, at load, into [`Op`]s.
//!
//! This is the split tract makes between a model and its plans: the model is what the file
//! says, checked (every operator known, its attributes read, its input count right); a
//! [`Plan`](crate::Plan) is that model compiled for given inputs, and runs.

use std::collections::HashMap;

use crate::error::NativeResult;
use crate::onnx::{self, node_label, ValueInfo};
use crate::operators::OPERATORS;
use crate::ops::Op;
use crate::tensor::Tensor;

/// A decoded node: its operator and where its tensors come from and go.
#[derive(Debug, Clone)]
pub struct OpNode {
    pub op: Op,
    /// The ONNX operator name, for messages and profiles.
    pub op_type: &'static str,
    pub name: String,
    /// Input names; an empty name is an absent optional input.
    pub inputs: Vec<String>,
    pub output: String,
}

impl OpNode {
    /// `Op node 'name'`, for messages.
    pub fn label(&self) -> String {
        node_label(self.op_type, &self.name)
    }
}

/// A decoded ONNX model: its nodes as typed operators, its initializers, its declared inputs
/// and outputs.
#[derive(Debug, Clone, Default)]
pub struct Model {
    pub(crate) nodes: Vec<OpNode>,
    pub(crate) initializers: Vec<(String, Tensor)>,
    pub(crate) inputs: Vec<ValueInfo>,
    pub(crate) outputs: Vec<String>,
}

impl Model {
    /// Reads and decodes an ONNX model file's bytes.
    pub fn from_bytes(bytes: &[u8]) -> NativeResult<Model> {
        Model::decode(onnx::parse_model(bytes)?)
    }

    /// Decodes every node of `model`: an operator the native backend does not run, or a
    /// node it cannot read, is an error naming the operator and the node.
    pub(crate) fn decode(model: onnx::Model) -> NativeResult<Model> {
        let g = model.graph;
        let mut nodes = Vec::with_capacity(g.nodes.len());
        for node in g.nodes {
            let op = Op::decode(&node, model.opset).map_err(|e| e.at_node(node.label()))?;
            let op_type = OPERATORS
                .iter()
                .find(|(n, ..)| *n == node.op)
                .map_or("?", |(n, ..)| *n);
            let output = node.outputs.into_iter().next().unwrap_or_default();
            nodes.push(OpNode {
                op,
                op_type,
                name: node.name,
                inputs: node.inputs,
                output,
            });
        }
        Ok(Model {
            nodes,
            initializers: g.initializers,
            inputs: g.inputs,
            outputs: g.outputs.into_iter().map(|o| o.name).collect(),
        })
    }

    /// How many nodes the graph has.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// The tensors the file stores (weights, fixed tables), by name.
    pub fn initializers(&self) -> &[(String, Tensor)] {
        &self.initializers
    }

    /// The names of the graph's declared inputs, in the file's order.
    pub fn input_names(&self) -> impl Iterator<Item = &str> {
        self.inputs.iter().map(|i| i.name.as_str())
    }

    /// The names of the graph's outputs, in the file's order.
    pub fn outputs(&self) -> &[String] {
        &self.outputs
    }

    pub fn has_input(&self, name: &str) -> bool {
        self.inputs.iter().any(|i| i.name == name)
    }

    /// The dimensions the model declares for input `name` (`None` entries are symbolic).
    pub fn input_dims(&self, name: &str) -> Option<&[Option<i64>]> {
        self.inputs
            .iter()
            .find(|i| i.name == name)
            .and_then(|i| i.dims.as_deref())
    }

    /// The operators the model uses, sorted, each once.
    pub fn operators(&self) -> Vec<&'static str> {
        let mut ops: Vec<&'static str> = self.nodes.iter().map(|n| n.op_type).collect();
        ops.sort_unstable();
        ops.dedup();
        ops
    }

    /// The rows of a `[.., rows, 3]` initializer that an elementwise node combines with input
    /// `name`: the vertex count of a frame input whose vertex dimension is symbolic, read off
    /// the per-vertex standardisation a bundle graph begins with.
    pub fn xyz_rows_combined_with(&self, name: &str) -> Option<i64> {
        let inits: HashMap<&str, &Tensor> = self
            .initializers
            .iter()
            .map(|(n, t)| (n.as_str(), t))
            .collect();
        self.nodes
            .iter()
            .filter(|n| matches!(n.op, Op::Binary(_)) && n.inputs.iter().any(|i| i == name))
            .flat_map(|n| n.inputs.iter())
            .filter_map(|i| inits.get(i.as_str()))
            .find_map(|t| match t.shape() {
                [.., v, 3] => i64::try_from(*v).ok(),
                _ => None,
            })
    }
}
