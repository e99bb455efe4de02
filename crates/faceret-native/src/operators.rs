//! The operator table: every operator the executor runs, with the inputs it takes. A leaf
//! module (it imports nothing), so that the decoder ([`crate::ops`]), the model and the error
//! messages ([`crate::error`], which list the operators) all read one table without importing
//! each other.

/// Every operator the native backend runs, with its least and most inputs.
pub const OPERATORS: &[(&str, usize, usize)] = &[
    ("Abs", 1, 1),
    ("Add", 2, 2),
    ("BatchNormalization", 5, 5),
    ("Cast", 1, 1),
    ("Clip", 1, 3),
    ("Concat", 1, MAX_INPUTS),
    ("Constant", 0, 0),
    ("ConstantOfShape", 1, 1),
    ("Div", 2, 2),
    ("Einsum", 2, 2),
    ("Elu", 1, 1),
    ("Equal", 2, 2),
    ("Expand", 2, 2),
    ("Gather", 2, 2),
    ("Gemm", 2, 3),
    ("Greater", 2, 2),
    ("Identity", 1, 1),
    ("LeakyRelu", 1, 1),
    ("MatMul", 2, 2),
    ("Max", 2, 2),
    ("Min", 2, 2),
    ("Mul", 2, 2),
    ("Neg", 1, 1),
    ("Pow", 2, 2),
    ("Range", 3, 3),
    ("Reciprocal", 1, 1),
    ("ReduceL2", 1, 2),
    ("ReduceMax", 1, 2),
    ("ReduceMean", 1, 2),
    ("ReduceSum", 1, 2),
    ("Relu", 1, 1),
    ("Reshape", 2, 2),
    ("Shape", 1, 1),
    ("Sigmoid", 1, 1),
    ("Slice", 1, 5),
    ("Sqrt", 1, 1),
    ("Squeeze", 1, 2),
    ("Sub", 2, 2),
    ("Transpose", 1, 1),
    ("Unsqueeze", 1, 2),
    ("Where", 3, 3),
];

/// Most inputs of one node (a plan step keeps its inputs on the stack).
pub const MAX_INPUTS: usize = 16;
