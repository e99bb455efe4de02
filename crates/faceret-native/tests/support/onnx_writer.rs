//! A small ONNX writer for tests and benchmarks: the protobuf wire format by hand, so that each
//! test shows exactly what the file holds (a crafted shape, data that does not fill its
//! dimensions, an attribute of the wrong kind). `faceret`'s tests include it too
//! (`#[path]`), for models run through a bundle.

#![allow(dead_code)] // each includer uses some of it

pub fn varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

pub fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, (u64::from(field) << 3) | u64::from(wire));
}

pub fn bytes_field(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    key(out, field, 2);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

pub fn int_field(out: &mut Vec<u8>, field: u32, v: i64) {
    key(out, field, 0);
    varint(out, v as u64);
}

pub fn packed_ints(out: &mut Vec<u8>, field: u32, vs: &[i64]) {
    let mut p = Vec::new();
    for &v in vs {
        varint(&mut p, v as u64);
    }
    bytes_field(out, field, &p);
}

/// A TensorProto: dims, element type (1 float, 7 int64), and stored values.
pub enum Stored<'a> {
    Floats(&'a [f32]),
    Ints(&'a [i64]),
    Raw(&'a [u8]),
    Nothing,
}

pub fn tensor(name: &str, dims: &[i64], dtype: i64, data: Stored<'_>) -> Vec<u8> {
    let mut t = Vec::new();
    packed_ints(&mut t, 1, dims);
    int_field(&mut t, 2, dtype);
    match data {
        Stored::Floats(v) => {
            let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            bytes_field(&mut t, 4, &b);
        }
        Stored::Ints(v) => packed_ints(&mut t, 7, v),
        Stored::Raw(b) => bytes_field(&mut t, 9, b),
        Stored::Nothing => {}
    }
    bytes_field(&mut t, 8, name.as_bytes());
    t
}

pub enum AttrValue<'a> {
    Int(i64),
    Ints(&'a [i64]),
    Tensor(Vec<u8>),
    Str(&'a str),
}

pub fn attribute(name: &str, v: AttrValue<'_>) -> Vec<u8> {
    let mut a = Vec::new();
    bytes_field(&mut a, 1, name.as_bytes());
    match v {
        AttrValue::Int(i) => {
            int_field(&mut a, 3, i);
            int_field(&mut a, 20, 2);
        }
        AttrValue::Ints(v) => {
            packed_ints(&mut a, 8, v);
            int_field(&mut a, 20, 7);
        }
        AttrValue::Tensor(t) => {
            bytes_field(&mut a, 5, &t);
            int_field(&mut a, 20, 4);
        }
        AttrValue::Str(s) => {
            bytes_field(&mut a, 4, s.as_bytes());
            int_field(&mut a, 20, 3);
        }
    }
    a
}

pub fn node(op: &str, name: &str, ins: &[&str], outs: &[&str], attrs: Vec<Vec<u8>>) -> Vec<u8> {
    node_in_domain(op, "", name, ins, outs, attrs)
}

pub fn node_in_domain(
    op: &str,
    domain: &str,
    name: &str,
    ins: &[&str],
    outs: &[&str],
    attrs: Vec<Vec<u8>>,
) -> Vec<u8> {
    let mut n = Vec::new();
    for i in ins {
        bytes_field(&mut n, 1, i.as_bytes());
    }
    for o in outs {
        bytes_field(&mut n, 2, o.as_bytes());
    }
    bytes_field(&mut n, 3, name.as_bytes());
    bytes_field(&mut n, 4, op.as_bytes());
    for a in attrs {
        bytes_field(&mut n, 5, &a);
    }
    if !domain.is_empty() {
        bytes_field(&mut n, 7, domain.as_bytes());
    }
    n
}

/// The inputs of a bundle graph (docs/bundle.md), in its order.
pub const BUNDLE_INPUTS: [&str; 14] = [
    "a_vertices",
    "b_vertices",
    "a_mesh_nbr_idx",
    "a_mesh_nbr_w",
    "a_assign",
    "a_pool_w",
    "a_pooled_nbr_idx",
    "a_pooled_nbr_w",
    "b_mesh_nbr_idx",
    "b_mesh_nbr_w",
    "b_assign",
    "b_pool_w",
    "b_pooled_nbr_idx",
    "b_pooled_nbr_w",
];

/// A model with the bundle interface whose A→B output depends on the f32 tensor `crafted`
/// computed by `nodes` (summed, times zero, added to the frame), B→A the identity.
pub fn bundle_model(mut nodes: Vec<Vec<u8>>, initializers: Vec<Vec<u8>>) -> Vec<u8> {
    nodes.push(node(
        "ReduceSum",
        "sum",
        &["crafted"],
        &["s"],
        vec![attribute("keepdims", AttrValue::Int(0))],
    ));
    nodes.push(node("Mul", "zero", &["s", "z"], &["s0"], vec![]));
    nodes.push(node(
        "Add",
        "out",
        &["a_vertices", "s0"],
        &["b_from_a"],
        vec![],
    ));
    nodes.push(node(
        "Identity",
        "back",
        &["b_vertices"],
        &["a_from_b"],
        vec![],
    ));
    let mut inits = initializers;
    inits.push(tensor("z", &[], 1, Stored::Floats(&[0.0])));
    graph_model(&nodes, &inits, &BUNDLE_INPUTS, &["b_from_a", "a_from_b"])
}

/// A model (IR version 8, opset 18) of `nodes` and `initializers` with inputs and outputs by
/// name (no declared shapes).
pub fn graph_model(
    nodes: &[Vec<u8>],
    initializers: &[Vec<u8>],
    inputs: &[&str],
    outputs: &[&str],
) -> Vec<u8> {
    let mut g = Vec::new();
    for n in nodes {
        bytes_field(&mut g, 1, n);
    }
    bytes_field(&mut g, 2, b"crafted");
    for t in initializers {
        bytes_field(&mut g, 5, t);
    }
    for (field, names) in [(11, inputs), (12, outputs)] {
        for name in names {
            let mut vi = Vec::new();
            bytes_field(&mut vi, 1, name.as_bytes());
            bytes_field(&mut g, field, &vi);
        }
    }
    let mut m = Vec::new();
    int_field(&mut m, 1, 8);
    let mut opset = Vec::new();
    int_field(&mut opset, 2, 18);
    bytes_field(&mut m, 8, &opset);
    bytes_field(&mut m, 7, &g);
    m
}
