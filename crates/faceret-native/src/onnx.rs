//! A small ONNX reader: the protobuf wire format and the part of ONNX's `onnx.proto` the
//! native backend reads (ModelProto → GraphProto → nodes, attributes, initializers, the
//! inputs' shapes). Tensors are decoded to f32, i64 or bool.
//!
//! Hand-written rather than generated with prost (as tract and candle do) because it
//! measurably wins. Against prost 0.14 structs generated from `onnx.proto` (with zero-copy
//! `Bytes`), reading and decoding models/demo's 3.2 MB model takes 0.33 ms against 0.58 ms
//! and models/demo_paper's 0.21 ms against 0.60 ms (prost's default `Vec<u8>`, which copies
//! the raw data: 5–7 ms); prost adds 95 KB to a stripped binary and 4.5 s of CPU to each
//! release build of faceret (its crates ~10 s once). A whole bundle load (6–15 ms on this
//! machine) differs by less than its noise. The part prost would replace is the wire reader
//! below (~150 lines); turning ONNX tensors into checked [`Tensor`]s is needed either way.
//!
//! Every read is bounds-checked, every length and
//! element count checked before anything is allocated from it: a malformed file is an
//! error, never a panic.

use crate::error::{NativeError, NativeResult};
use crate::tensor::{element_count_of, Tensor};

/// Problems while decoding; the caller adds the file name.
pub type Decode<T> = NativeResult<T>;

#[derive(Debug, Clone, Default)]
pub struct Model {
    pub graph: Graph,
    /// The default-domain opset version (0 when the model names none).
    pub opset: i64,
}

#[derive(Debug, Clone, Default)]
pub struct Graph {
    pub nodes: Vec<Node>,
    pub initializers: Vec<(String, Tensor)>,
    pub inputs: Vec<ValueInfo>,
    pub outputs: Vec<ValueInfo>,
}

/// A graph input or output: its name and, when the model gives them, its dimensions
/// (`None` for a symbolic one).
#[derive(Debug, Clone, Default)]
pub struct ValueInfo {
    pub name: String,
    pub dims: Option<Vec<Option<i64>>>,
}

#[derive(Debug, Clone, Default)]
pub struct Node {
    pub op: String,
    pub domain: String,
    pub name: String,
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
    pub attrs: Vec<(String, Attr)>,
}

#[derive(Debug, Clone)]
pub enum Attr {
    Float(f32),
    Int(i64),
    Bytes(Vec<u8>),
    Tensor(Tensor),
    Floats(Vec<f32>),
    Ints(Vec<i64>),
    /// A subgraph or another kind this reader does not model (named).
    Unsupported(&'static str),
}

impl Attr {
    pub fn kind(&self) -> &'static str {
        match self {
            Attr::Float(_) => "a float",
            Attr::Int(_) => "an int",
            Attr::Bytes(_) => "a string",
            Attr::Tensor(_) => "a tensor",
            Attr::Floats(_) => "floats",
            Attr::Ints(_) => "ints",
            Attr::Unsupported(k) => k,
        }
    }
}

impl Node {
    pub fn attr(&self, name: &str) -> Option<&Attr> {
        self.attrs.iter().find(|(n, _)| n == name).map(|(_, a)| a)
    }

    /// `op 'name'` for messages.
    pub fn label(&self) -> String {
        node_label(&self.op, &self.name)
    }
}

/// `Op node 'name'` (or `Op node` when it has no name), for messages.
pub fn node_label(op: &str, name: &str) -> String {
    if name.is_empty() {
        format!("{op} node")
    } else {
        format!("{op} node '{name}'")
    }
}

/// A protobuf field: number and value.
enum Field<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Reader { buf, at: 0 }
    }

    fn done(&self) -> bool {
        self.at >= self.buf.len()
    }

    fn varint(&mut self) -> Decode<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self
                .buf
                .get(self.at)
                .ok_or_else(|| NativeError::malformed("truncated protobuf (varint)"))?;
            self.at += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(NativeError::malformed("malformed protobuf varint"))
    }

    fn take(&mut self, n: u64) -> Decode<&'a [u8]> {
        let end = usize::try_from(n)
            .ok()
            .and_then(|n| self.at.checked_add(n))
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| NativeError::malformed("truncated protobuf field"))?;
        let s = &self.buf[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn fixed<const N: usize>(&mut self) -> Decode<[u8; N]> {
        let s = self.take(N as u64)?;
        let mut out = [0u8; N];
        out.copy_from_slice(s);
        Ok(out)
    }

    fn next(&mut self) -> Decode<Option<(u32, Field<'a>)>> {
        if self.done() {
            return Ok(None);
        }
        let key = self.varint()?;
        let number = u32::try_from(key >> 3)
            .map_err(|_| NativeError::malformed("malformed protobuf field number"))?;
        let field = match key & 7 {
            0 => Field::Varint(self.varint()?),
            1 => Field::Fixed64(u64::from_le_bytes(self.fixed::<8>()?)),
            2 => {
                let n = self.varint()?;
                Field::Bytes(self.take(n)?)
            }
            5 => Field::Fixed32(u32::from_le_bytes(self.fixed::<4>()?)),
            w => {
                return Err(NativeError::malformed(format!(
                    "unsupported protobuf wire type {w}"
                )))
            }
        };
        Ok(Some((number, field)))
    }
}

fn string(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Repeated varints, packed or not.
fn push_varints(field: Field<'_>, out: &mut Vec<i64>) -> Decode<()> {
    match field {
        Field::Varint(v) => out.push(v as i64),
        Field::Bytes(b) => {
            let mut r = Reader::new(b);
            while !r.done() {
                out.push(r.varint()? as i64);
            }
        }
        _ => return Err(NativeError::malformed("expected varints")),
    }
    Ok(())
}

/// Little-endian values of `N` bytes, the whole of `b` (a length not a multiple of `N` is an
/// error, not silently cut).
fn fixed_values<const N: usize, T>(
    b: &[u8],
    what: &str,
    f: impl Fn([u8; N]) -> T,
) -> Decode<Vec<T>> {
    if b.len() % N != 0 {
        return Err(NativeError::malformed(format!(
            "{what}: {} bytes is not a whole number of {N}-byte values",
            b.len()
        )));
    }
    Ok(b.chunks_exact(N)
        .map(|c| {
            let mut a = [0u8; N];
            a.copy_from_slice(c);
            f(a)
        })
        .collect())
}

/// Repeated floats, packed or not.
fn push_floats(field: Field<'_>, out: &mut Vec<f32>) -> Decode<()> {
    match field {
        Field::Fixed32(v) => out.push(f32::from_bits(v)),
        Field::Bytes(b) => out.extend(fixed_values(b, "packed floats", f32::from_le_bytes)?),
        _ => return Err(NativeError::malformed("expected floats")),
    }
    Ok(())
}

fn push_doubles(field: Field<'_>, out: &mut Vec<f64>) -> Decode<()> {
    match field {
        Field::Fixed64(v) => out.push(f64::from_bits(v)),
        Field::Bytes(b) => out.extend(fixed_values(b, "packed doubles", f64::from_le_bytes)?),
        _ => return Err(NativeError::malformed("expected doubles")),
    }
    Ok(())
}

pub fn parse_model(bytes: &[u8]) -> Decode<Model> {
    let mut r = Reader::new(bytes);
    let mut model = Model::default();
    let mut graph = None;
    while let Some((n, f)) = r.next()? {
        match (n, f) {
            (7, Field::Bytes(b)) => graph = Some(parse_graph(b)?),
            (8, Field::Bytes(b)) => {
                let (mut domain, mut version) = (String::new(), 0i64);
                let mut o = Reader::new(b);
                while let Some((m, g)) = o.next()? {
                    match (m, g) {
                        (1, Field::Bytes(s)) => domain = string(s),
                        (2, Field::Varint(v)) => version = v as i64,
                        _ => {}
                    }
                }
                if domain.is_empty() || domain == "ai.onnx" {
                    model.opset = version;
                }
            }
            _ => {}
        }
    }
    model.graph = graph.ok_or_else(|| NativeError::graph("the model has no graph"))?;
    Ok(model)
}

fn parse_graph(bytes: &[u8]) -> Decode<Graph> {
    let mut r = Reader::new(bytes);
    let mut g = Graph::default();
    while let Some((n, f)) = r.next()? {
        match (n, f) {
            (1, Field::Bytes(b)) => g.nodes.push(parse_node(b)?),
            (5, Field::Bytes(b)) => g.initializers.push(parse_tensor(b)?),
            (11, Field::Bytes(b)) => g.inputs.push(parse_value_info(b)?),
            (12, Field::Bytes(b)) => g.outputs.push(parse_value_info(b)?),
            (15, Field::Bytes(_)) => {
                return Err(NativeError::unsupported(
                    "sparse initializers are not supported",
                ))
            }
            _ => {}
        }
    }
    Ok(g)
}

/// ValueInfoProto: name (1), type (2) → TypeProto.tensor_type (1) → shape (2) → dim (1) →
/// dim_value (1) or dim_param (2).
fn parse_value_info(bytes: &[u8]) -> Decode<ValueInfo> {
    let mut r = Reader::new(bytes);
    let mut info = ValueInfo::default();
    while let Some((n, f)) = r.next()? {
        match (n, f) {
            (1, Field::Bytes(b)) => info.name = string(b),
            (2, Field::Bytes(b)) => info.dims = tensor_type_dims(b)?,
            _ => {}
        }
    }
    Ok(info)
}

fn tensor_type_dims(type_proto: &[u8]) -> Decode<Option<Vec<Option<i64>>>> {
    let mut dims = None;
    let mut r = Reader::new(type_proto);
    while let Some((n, f)) = r.next()? {
        let (1, Field::Bytes(tensor)) = (n, f) else {
            continue;
        };
        let mut t = Reader::new(tensor);
        while let Some((m, g)) = t.next()? {
            let (2, Field::Bytes(shape)) = (m, g) else {
                continue;
            };
            let mut list = Vec::new();
            let mut s = Reader::new(shape);
            while let Some((k, h)) = s.next()? {
                let (1, Field::Bytes(dim)) = (k, h) else {
                    continue;
                };
                let mut value = None;
                let mut d = Reader::new(dim);
                while let Some((j, v)) = d.next()? {
                    if let (1, Field::Varint(v)) = (j, v) {
                        value = Some(v as i64);
                    }
                }
                list.push(value);
            }
            dims = Some(list);
        }
    }
    Ok(dims)
}

fn parse_node(bytes: &[u8]) -> Decode<Node> {
    let mut r = Reader::new(bytes);
    let mut node = Node::default();
    while let Some((n, f)) = r.next()? {
        match (n, f) {
            (1, Field::Bytes(b)) => node.inputs.push(string(b)),
            (2, Field::Bytes(b)) => node.outputs.push(string(b)),
            (3, Field::Bytes(b)) => node.name = string(b),
            (4, Field::Bytes(b)) => node.op = string(b),
            (5, Field::Bytes(b)) => node.attrs.push(parse_attr(b)?),
            (7, Field::Bytes(b)) => node.domain = string(b),
            _ => {}
        }
    }
    Ok(node)
}

fn parse_attr(bytes: &[u8]) -> Decode<(String, Attr)> {
    let mut r = Reader::new(bytes);
    let mut name = String::new();
    let mut kind = 0u64;
    let (mut f, mut i, mut s, mut t) = (None, None, None, None);
    let (mut floats, mut ints) = (Vec::new(), Vec::new());
    let mut other = None;
    while let Some((n, field)) = r.next()? {
        match (n, field) {
            (1, Field::Bytes(b)) => name = string(b),
            (2, Field::Fixed32(v)) => f = Some(f32::from_bits(v)),
            (3, Field::Varint(v)) => i = Some(v as i64),
            (4, Field::Bytes(b)) => s = Some(b.to_vec()),
            (5, Field::Bytes(b)) => t = Some(parse_tensor(b)?.1),
            (6, _) | (11, _) => other = Some("a graph"),
            (7, field) => push_floats(field, &mut floats)?,
            (8, field) => push_varints(field, &mut ints)?,
            (9, _) => other = Some("strings"),
            (10, _) => other = Some("tensors"),
            (20, Field::Varint(v)) => kind = v,
            _ => {}
        }
    }
    // AttributeProto.AttributeType: FLOAT 1, INT 2, STRING 3, TENSOR 4, GRAPH 5, FLOATS 6,
    // INTS 7, STRINGS 8, TENSORS 9, GRAPHS 10.
    let attr = match kind {
        1 => Attr::Float(f.unwrap_or(0.0)),
        2 => Attr::Int(i.unwrap_or(0)),
        3 => Attr::Bytes(s.unwrap_or_default()),
        4 => Attr::Tensor(
            t.ok_or_else(|| NativeError::malformed("tensor attribute without a tensor"))?,
        ),
        6 => Attr::Floats(floats),
        7 => Attr::Ints(ints),
        _ => match (other, f, i, s, t) {
            (Some(k), ..) => Attr::Unsupported(k),
            (None, Some(f), ..) => Attr::Float(f),
            (None, None, Some(i), ..) => Attr::Int(i),
            (None, None, None, Some(s), _) => Attr::Bytes(s),
            (None, None, None, None, Some(t)) => Attr::Tensor(t),
            _ if !ints.is_empty() => Attr::Ints(ints),
            _ if !floats.is_empty() => Attr::Floats(floats),
            _ => Attr::Unsupported("an empty attribute"),
        },
    };
    Ok((name, attr))
}

/// Sign-extends the low `width` bytes of `v`.
fn sign_extend(v: i64, width: usize) -> i64 {
    let bits = 8 * width as u32;
    if bits >= 64 {
        v
    } else {
        (v << (64 - bits)) >> (64 - bits)
    }
}

/// TensorProto → (name, tensor). The element count is checked against the limits, and the
/// data's length against the dimensions, before any value is decoded.
pub fn parse_tensor(bytes: &[u8]) -> Decode<(String, Tensor)> {
    let mut r = Reader::new(bytes);
    let mut name = String::new();
    let mut dims = Vec::new();
    let mut dtype = 0i64;
    let mut raw: Option<&[u8]> = None;
    let (mut floats, mut ints, mut doubles) = (Vec::new(), Vec::new(), Vec::new());
    let mut external = false;
    while let Some((n, f)) = r.next()? {
        match (n, f) {
            (1, f) => push_varints(f, &mut dims)?,
            (2, Field::Varint(v)) => dtype = v as i64,
            (4, f) => push_floats(f, &mut floats)?,
            (5, f) | (7, f) | (11, f) => push_varints(f, &mut ints)?,
            (8, Field::Bytes(b)) => name = string(b),
            (9, Field::Bytes(b)) => raw = Some(b),
            (10, f) => push_doubles(f, &mut doubles)?,
            (14, Field::Varint(1)) => external = true,
            _ => {}
        }
    }
    let place = format!("tensor '{name}'");
    let bad = |e: NativeError| e.within(place.as_str());
    if external {
        return Err(bad(NativeError::unsupported(
            "stored as external data (bundles hold one file)",
        )));
    }
    let shape: Vec<usize> = dims
        .iter()
        .map(|&d| {
            usize::try_from(d).map_err(|_| bad(NativeError::malformed(format!("dimension {d}"))))
        })
        .collect::<Decode<_>>()?;
    // TensorProto.DataType: FLOAT 1, UINT8 2, INT8 3, UINT16 4, INT16 5, INT32 6, INT64 7,
    // BOOL 9, DOUBLE 11, UINT32 12. (width on file, decoded element size)
    let (width, size) = match dtype {
        1 => (4, 4),
        11 => (8, 4),
        7 => (8, 8),
        6 | 12 => (4, 8),
        4 | 5 => (2, 8),
        2 | 3 => (1, 8),
        9 => (1, 1),
        other => {
            return Err(bad(NativeError::unsupported(format!(
                "element type {other} is not supported"
            ))))
        }
    };
    let count = element_count_of(&shape, size).map_err(bad)?;
    let typed = match dtype {
        1 => floats.len(),
        11 => doubles.len(),
        _ => ints.len(),
    };
    let stored = match raw {
        Some(b) => b.len() / width,
        None => typed,
    };
    if raw.is_some_and(|b| b.len() != count.saturating_mul(width)) || stored != count {
        let got = raw.map_or(typed, |b| b.len() / width);
        return Err(bad(NativeError::malformed(format!(
            "{got} values stored for dimensions {shape:?} ({count} values)"
        ))));
    }
    let t = match (dtype, raw) {
        (1, Some(b)) => Tensor::f32(shape, fixed_values(b, "raw data", f32::from_le_bytes)?),
        (1, None) => Tensor::f32(shape, floats),
        (11, Some(b)) => Tensor::f32(
            shape,
            fixed_values(b, "raw data", |c| f64::from_le_bytes(c) as f32)?,
        ),
        (11, None) => Tensor::f32(shape, doubles.iter().map(|&d| d as f32).collect()),
        (9, Some(b)) => Tensor::bool(shape, b.iter().map(|&x| x != 0).collect()),
        (9, None) => Tensor::bool(shape, ints.iter().map(|&x| x != 0).collect()),
        (_, Some(b)) => {
            let signed = matches!(dtype, 3 | 5 | 6 | 7);
            let data = b
                .chunks_exact(width)
                .map(|c| {
                    let v = c
                        .iter()
                        .enumerate()
                        .fold(0i64, |v, (k, &byte)| v | (i64::from(byte) << (8 * k)));
                    if signed {
                        sign_extend(v, width)
                    } else {
                        v
                    }
                })
                .collect();
            Tensor::i64(shape, data)
        }
        (_, None) => Tensor::i64(shape, ints),
    }
    .map_err(bad)?;
    Ok((name, t))
}
