//! The operators of the native backend (ONNX default domain), decoded once at load.
//!
//! [`Op::decode`] turns an ONNX node into a typed operator with its attributes read and
//! checked (an unknown operator, a missing or malformed attribute, a wrong input count is an
//! error naming the node, at load); [`Op::run`] then runs it on tensors without looking
//! anything up by name. Only the operators of the graphs faceret exports and ships are
//! kept ([`OPERATORS`]), each tested against onnxruntime (`crates/faceret-native/tests/ops.rs`).
//!
//! Every operator writes into an output tensor it is handed and resizes it only when its
//! capacity is too small, so a plan that has run once runs again without allocating.

mod broadcast;
mod elementwise;
mod linalg;
mod reduce;
mod shape;

use super::error::{NativeError, NativeResult};
use super::onnx::{self, Attr};
use super::operators::OPERATORS;
use super::tensor::{DType, Tensor, MAX_RANK};

pub use elementwise::{Binary, Compare, Unary};
pub use linalg::Einsum;
pub use reduce::Reduce;
pub use shape::keeps_layout;

pub type OpResult = NativeResult<()>;

/// A short list of integers (axes, a permutation) kept inline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ints {
    v: [i64; MAX_RANK],
    n: usize,
}

impl Ints {
    pub fn from_slice(s: &[i64]) -> NativeResult<Ints> {
        if s.len() > MAX_RANK {
            return Err(NativeError::limit(format!(
                "{} values where at most {MAX_RANK} are expected",
                s.len()
            )));
        }
        let mut v = [0i64; MAX_RANK];
        v[..s.len()].copy_from_slice(s);
        Ok(Ints { v, n: s.len() })
    }

    /// The values of a small integer tensor (an i64 or bool input).
    pub fn of_tensor(t: &Tensor) -> NativeResult<Ints> {
        match t.data() {
            super::tensor::Data::I64(v) => Ints::from_slice(v),
            super::tensor::Data::Bool(v) => {
                let mut out = Ints::from_slice(&[])?;
                if v.len() > MAX_RANK {
                    return Err(NativeError::limit(format!(
                        "{} values where at most {MAX_RANK} are expected",
                        v.len()
                    )));
                }
                for (o, &b) in out.v.iter_mut().zip(v) {
                    *o = i64::from(b);
                }
                out.n = v.len();
                Ok(out)
            }
            super::tensor::Data::F32(_) => Err(NativeError::operand("expected an integer tensor")),
        }
    }
}

impl std::ops::Deref for Ints {
    type Target = [i64];
    fn deref(&self) -> &[i64] {
        &self.v[..self.n]
    }
}

/// Slice's starts, ends, axes and steps as attributes (opset < 10).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SliceAttrs {
    pub starts: Ints,
    pub ends: Ints,
    pub axes: Option<Ints>,
}

/// One decoded operator with its attributes.
#[derive(Debug, Clone)]
pub enum Op {
    Binary(Binary),
    Compare(Compare),
    Where,
    Unary(Unary),
    /// Bounds from attributes (opset < 11); inputs 1 and 2 override them.
    Clip {
        min: f32,
        max: f32,
    },
    Cast {
        to: DType,
    },
    Identity,
    Reshape {
        allowzero: bool,
    },
    /// `None`: reverse the dimensions.
    Transpose {
        perm: Option<Ints>,
    },
    Gather {
        axis: i64,
    },
    Concat {
        axis: i64,
    },
    Slice {
        attrs: Option<SliceAttrs>,
    },
    /// Axes from the attribute (opset < 13) or input 1.
    Unsqueeze {
        axes: Option<Ints>,
    },
    Squeeze {
        axes: Option<Ints>,
    },
    Expand,
    Shape {
        start: i64,
        end: Option<i64>,
    },
    Constant(Tensor),
    /// The one value to fill with.
    ConstantOfShape(Tensor),
    Range,
    Reduce {
        kind: Reduce,
        axes: Option<Ints>,
        keepdims: bool,
        noop_with_empty_axes: bool,
    },
    MatMul,
    Gemm {
        alpha: f32,
        beta: f32,
        trans_a: bool,
        trans_b: bool,
    },
    Einsum(Box<Einsum>),
    BatchNormalization {
        epsilon: f32,
    },
}

/// Reads a node's attributes, each checked for its kind.
struct Attrs<'a>(&'a onnx::Node);

impl Attrs<'_> {
    fn get(&self, name: &str) -> Option<&Attr> {
        self.0.attr(name)
    }

    fn wrong(&self, name: &str, want: &str, got: &Attr) -> NativeError {
        NativeError::attribute(format!(
            "attribute '{name}' should be {want}, it is {}",
            got.kind()
        ))
    }

    fn int(&self, name: &str, default: i64) -> NativeResult<i64> {
        match self.get(name) {
            None => Ok(default),
            Some(Attr::Int(i)) => Ok(*i),
            Some(a) => Err(self.wrong(name, "an int", a)),
        }
    }

    fn flag(&self, name: &str, default: bool) -> NativeResult<bool> {
        match self.int(name, i64::from(default))? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(NativeError::attribute(format!(
                "attribute '{name}' is {v}, expected 0 or 1"
            ))),
        }
    }

    fn float(&self, name: &str, default: f32) -> NativeResult<f32> {
        match self.get(name) {
            None => Ok(default),
            Some(Attr::Float(f)) => Ok(*f),
            Some(a) => Err(self.wrong(name, "a float", a)),
        }
    }

    fn ints(&self, name: &str) -> NativeResult<Option<Ints>> {
        match self.get(name) {
            None => Ok(None),
            Some(Attr::Ints(v)) => Ints::from_slice(v)
                .map(Some)
                .map_err(|e| e.within(format!("attribute '{name}'"))),
            Some(a) => Err(self.wrong(name, "ints", a)),
        }
    }

    fn tensor(&self, name: &str) -> NativeResult<Option<&Tensor>> {
        match self.get(name) {
            None => Ok(None),
            Some(Attr::Tensor(t)) => Ok(Some(t)),
            Some(a) => Err(self.wrong(name, "a tensor", a)),
        }
    }

    fn string(&self, name: &str) -> NativeResult<Option<&[u8]>> {
        match self.get(name) {
            None => Ok(None),
            Some(Attr::Bytes(b)) => Ok(Some(b)),
            Some(a) => Err(self.wrong(name, "a string", a)),
        }
    }
}

/// The element type of a Cast's `to` (TensorProto.DataType).
fn cast_target(to: i64) -> NativeResult<DType> {
    match to {
        1 => Ok(DType::F32),
        6 | 7 => Ok(DType::I64),
        9 => Ok(DType::Bool),
        t => Err(NativeError::unsupported(format!(
            "Cast to element type {t} is not supported (float 1, int32 6, int64 7, bool 9 are)"
        ))),
    }
}

impl Op {
    /// Decodes `node` (of a model with default-domain opset `opset`); the error says what is
    /// wrong, the caller adds which node.
    pub fn decode(node: &onnx::Node, opset: i64) -> NativeResult<Op> {
        if !(node.domain.is_empty() || node.domain == "ai.onnx") {
            return Err(NativeError::UnsupportedOperator {
                operator: format!("{}:{}", node.domain, node.op),
            });
        }
        let Some(&(_, lo, hi)) = OPERATORS.iter().find(|(name, ..)| *name == node.op) else {
            return Err(NativeError::UnsupportedOperator {
                operator: node.op.clone(),
            });
        };
        let given = node.inputs.len();
        if given < lo || given > hi {
            let want = if lo == hi {
                format!("{lo}")
            } else {
                format!("{lo} to {hi}")
            };
            return Err(NativeError::attribute(format!(
                "{given} inputs, {} takes {want}",
                node.op
            )));
        }
        if node.inputs.iter().take(lo).any(String::is_empty) {
            return Err(NativeError::attribute("a required input is empty"));
        }
        if node.outputs.len() != 1 || node.outputs[0].is_empty() {
            return Err(NativeError::unsupported(format!(
                "{} outputs; the native backend runs nodes with one",
                node.outputs.len()
            )));
        }
        let a = Attrs(node);
        let op = match node.op.as_str() {
            "Add" => Op::Binary(Binary::Add),
            "Sub" => Op::Binary(Binary::Sub),
            "Mul" => Op::Binary(Binary::Mul),
            "Div" => Op::Binary(Binary::Div),
            "Pow" => Op::Binary(Binary::Pow),
            "Max" => Op::Binary(Binary::Max),
            "Min" => Op::Binary(Binary::Min),
            "Equal" => Op::Compare(Compare::Equal),
            "Greater" => Op::Compare(Compare::Greater),
            "Where" => Op::Where,
            "Neg" => Op::Unary(Unary::Neg),
            "Abs" => Op::Unary(Unary::Abs),
            "Sqrt" => Op::Unary(Unary::Sqrt),
            "Reciprocal" => Op::Unary(Unary::Reciprocal),
            "Relu" => Op::Unary(Unary::Relu),
            "Sigmoid" => Op::Unary(Unary::Sigmoid),
            "LeakyRelu" => Op::Unary(Unary::LeakyRelu(a.float("alpha", 0.01)?)),
            "Elu" => Op::Unary(Unary::Elu(a.float("alpha", 1.0)?)),
            "Clip" => Op::Clip {
                min: a.float("min", f32::NEG_INFINITY)?,
                max: a.float("max", f32::INFINITY)?,
            },
            "Cast" => Op::Cast {
                to: cast_target(a.int("to", 1)?)?,
            },
            "Identity" => Op::Identity,
            "Reshape" => Op::Reshape {
                allowzero: a.flag("allowzero", false)?,
            },
            "Transpose" => {
                let perm = a.ints("perm")?;
                if let Some(p) = &perm {
                    shape::check_perm(p)?;
                }
                Op::Transpose { perm }
            }
            "Gather" => Op::Gather {
                axis: a.int("axis", 0)?,
            },
            "Concat" => Op::Concat {
                axis: a.int("axis", 0)?,
            },
            "Slice" => {
                let attrs = match (a.ints("starts")?, a.ints("ends")?) {
                    (Some(starts), Some(ends)) if opset < 10 => Some(SliceAttrs {
                        starts,
                        ends,
                        axes: a.ints("axes")?,
                    }),
                    _ if given < 3 => {
                        return Err(NativeError::attribute(
                            "Slice needs starts and ends (inputs 1 and 2)",
                        ))
                    }
                    _ => None,
                };
                Op::Slice { attrs }
            }
            "Unsqueeze" => {
                let axes = a.ints("axes")?;
                if axes.is_none() && given < 2 {
                    return Err(NativeError::attribute("Unsqueeze without axes"));
                }
                Op::Unsqueeze { axes }
            }
            "Squeeze" => Op::Squeeze {
                axes: a.ints("axes")?,
            },
            "Expand" => Op::Expand,
            "Shape" => Op::Shape {
                start: a.int("start", 0)?,
                end: match a.get("end") {
                    None => None,
                    Some(_) => Some(a.int("end", 0)?),
                },
            },
            "Constant" => Op::Constant(constant_value(&a)?),
            "ConstantOfShape" => Op::ConstantOfShape(match a.tensor("value")? {
                Some(t) if t.len() == 1 => t.clone(),
                Some(t) => {
                    return Err(NativeError::attribute(format!(
                        "attribute 'value' holds {} values, expected one",
                        t.len()
                    )))
                }
                None => Tensor::f32(vec![1], vec![0.0])?,
            }),
            "Range" => Op::Range,
            "ReduceSum" | "ReduceMean" | "ReduceL2" | "ReduceMax" => Op::Reduce {
                kind: match node.op.as_str() {
                    "ReduceSum" => Reduce::Sum,
                    "ReduceMean" => Reduce::Mean,
                    "ReduceL2" => Reduce::L2,
                    _ => Reduce::Max,
                },
                axes: a.ints("axes")?,
                keepdims: a.flag("keepdims", true)?,
                noop_with_empty_axes: a.flag("noop_with_empty_axes", false)?,
            },
            "MatMul" => Op::MatMul,
            "Gemm" => Op::Gemm {
                alpha: a.float("alpha", 1.0)?,
                beta: a.float("beta", 1.0)?,
                trans_a: a.flag("transA", false)?,
                trans_b: a.flag("transB", false)?,
            },
            "Einsum" => {
                let eq = a
                    .string("equation")?
                    .ok_or_else(|| NativeError::attribute("Einsum without an equation"))?;
                Op::Einsum(Box::new(Einsum::parse(eq)?))
            }
            "BatchNormalization" => {
                if a.flag("training_mode", false)? {
                    return Err(NativeError::unsupported(
                        "BatchNormalization in training mode",
                    ));
                }
                Op::BatchNormalization {
                    epsilon: a.float("epsilon", 1e-5)?,
                }
            }
            other => {
                return Err(NativeError::internal(format!(
                    "operator {other} has no decoder"
                )))
            }
        };
        Ok(op)
    }

    /// Whether this operator only changes how its first input's data is viewed (a reshape),
    /// so that a plan can move the buffer instead of copying it.
    pub fn is_view(&self) -> bool {
        matches!(
            self,
            Op::Reshape { .. } | Op::Squeeze { .. } | Op::Unsqueeze { .. } | Op::Identity
        )
    }

    /// Runs the operator on `ins` (absent optional inputs are `None`), writing `out`.
    pub fn run(
        &self,
        ins: &[Option<&Tensor>],
        out: &mut Tensor,
        scratch: &mut Vec<Tensor>,
    ) -> OpResult {
        let x = |i: usize| input(ins, i);
        match self {
            Op::Binary(b) => b.run(x(0)?, x(1)?, out),
            Op::Compare(c) => c.run(x(0)?, x(1)?, out),
            Op::Where => elementwise::where_op(x(0)?, x(1)?, x(2)?, out),
            Op::Unary(u) => u.run(x(0)?, out),
            Op::Clip { min, max } => {
                let bound = |i: usize, default: f32| -> NativeResult<f32> {
                    match optional(ins, i) {
                        None => Ok(default),
                        Some(t) => match t.as_f32()? {
                            [v] => Ok(*v),
                            v => Err(NativeError::shape(format!(
                                "Clip bound of {} values",
                                v.len()
                            ))),
                        },
                    }
                };
                elementwise::clip(x(0)?, bound(1, *min)?, bound(2, *max)?, out)
            }
            Op::Cast { to } => elementwise::cast(x(0)?, *to, out),
            Op::Identity => out.assign(x(0)?),
            Op::Reshape { allowzero } => shape::reshape(x(0)?, x(1)?, *allowzero, out),
            Op::Transpose { perm } => shape::transpose_op(x(0)?, perm.as_ref(), out),
            Op::Gather { axis } => shape::gather(x(0)?, x(1)?, *axis, out),
            Op::Concat { axis } => shape::concat(ins, *axis, out),
            Op::Slice { attrs } => shape::slice(ins, attrs.as_ref(), out),
            Op::Unsqueeze { axes } => {
                let axes = axes_of(optional(ins, 1), axes)?
                    .ok_or_else(|| NativeError::operand("Unsqueeze without axes"))?;
                shape::unsqueeze(x(0)?, &axes, out)
            }
            Op::Squeeze { axes } => {
                let axes = axes_of(optional(ins, 1), axes)?;
                shape::squeeze(x(0)?, axes.as_deref(), out)
            }
            Op::Expand => shape::expand(x(0)?, x(1)?, out),
            Op::Shape { start, end } => shape::shape_of(x(0)?, *start, *end, out),
            Op::Constant(t) => out.assign(t),
            Op::ConstantOfShape(value) => shape::constant_of_shape(x(0)?, value, out),
            Op::Range => shape::range(x(0)?, x(1)?, x(2)?, out),
            Op::Reduce {
                kind,
                axes,
                keepdims,
                noop_with_empty_axes,
            } => {
                let axes = axes_of(optional(ins, 1), axes)?;
                kind.run(
                    x(0)?,
                    axes.as_deref(),
                    *keepdims,
                    *noop_with_empty_axes,
                    out,
                )
            }
            Op::MatMul => linalg::matmul(x(0)?, x(1)?, out),
            Op::Gemm {
                alpha,
                beta,
                trans_a,
                trans_b,
            } => linalg::gemm(
                x(0)?,
                x(1)?,
                optional(ins, 2),
                (*alpha, *beta),
                (*trans_a, *trans_b),
                out,
            ),
            Op::Einsum(e) => e.run(x(0)?, x(1)?, out, scratch),
            Op::BatchNormalization { epsilon } => {
                linalg::batch_norm(x(0)?, [x(1)?, x(2)?, x(3)?, x(4)?], *epsilon, out)
            }
        }
    }
}

/// Input `i`, which must be present.
fn input<'t>(ins: &[Option<&'t Tensor>], i: usize) -> NativeResult<&'t Tensor> {
    optional(ins, i).ok_or_else(|| NativeError::operand(format!("input {i} is missing")))
}

/// Input `i` when given.
fn optional<'t>(ins: &[Option<&'t Tensor>], i: usize) -> Option<&'t Tensor> {
    ins.get(i).copied().flatten()
}

/// Axes from an input when given, else from the attribute.
fn axes_of(t: Option<&Tensor>, attr: &Option<Ints>) -> NativeResult<Option<Ints>> {
    match t {
        Some(t) => Ints::of_tensor(t).map(Some),
        None => Ok(*attr),
    }
}

/// A Constant node's value (exactly one of its value attributes).
fn constant_value(a: &Attrs<'_>) -> NativeResult<Tensor> {
    let mut found = Vec::new();
    if let Some(t) = a.tensor("value")? {
        found.push(t.clone());
    }
    if a.get("value_float").is_some() {
        found.push(Tensor::f32(vec![], vec![a.float("value_float", 0.0)?])?);
    }
    if let Some(v) = a.get("value_floats") {
        match v {
            Attr::Floats(v) => found.push(Tensor::f32(vec![v.len()], v.clone())?),
            other => return Err(a.wrong("value_floats", "floats", other)),
        }
    }
    if a.get("value_int").is_some() {
        found.push(Tensor::i64(vec![], vec![a.int("value_int", 0)?])?);
    }
    if let Some(v) = a.get("value_ints") {
        match v {
            Attr::Ints(v) => found.push(Tensor::i64(vec![v.len()], v.clone())?),
            other => return Err(a.wrong("value_ints", "ints", other)),
        }
    }
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(NativeError::attribute(
            "Constant without a supported value (value, value_float(s), value_int(s))",
        )),
        n => Err(NativeError::attribute(format!("Constant with {n} values"))),
    }
}

/// An axis in `0..rank` from a possibly negative one.
pub fn norm_axis(axis: i64, rank: usize) -> NativeResult<usize> {
    let r = rank as i64;
    let a = if axis < 0 { axis + r } else { axis };
    if (0..r).contains(&a) {
        Ok(a as usize)
    } else {
        Err(NativeError::shape(format!(
            "axis {axis} is out of range for rank {rank}"
        )))
    }
}
