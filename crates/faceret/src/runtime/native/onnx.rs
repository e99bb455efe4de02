//! A small ONNX reader: just enough of the protobuf format (ModelProto → GraphProto → nodes,
//! attributes, initializers) for the native backend. Tensors are decoded to f32, i64 or bool.

use super::tensor::Tensor;

/// Problems while decoding; the caller adds the file name.
pub type Decode<T> = std::result::Result<T, String>;

#[derive(Debug, Clone, Default)]
pub struct Model {
    pub graph: Graph,
    /// The default-domain opset version.
    pub opset: i64,
}

#[derive(Debug, Clone, Default)]
pub struct Graph {
    pub nodes: Vec<Node>,
    pub initializers: Vec<(String, Tensor)>,
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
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
    #[allow(dead_code)]
    Unsupported(&'static str),
}

impl Node {
    pub fn attr(&self, name: &str) -> Option<&Attr> {
        self.attrs.iter().find(|(n, _)| n == name).map(|(_, a)| a)
    }

    pub fn int(&self, name: &str, default: i64) -> i64 {
        match self.attr(name) {
            Some(Attr::Int(i)) => *i,
            _ => default,
        }
    }

    pub fn float(&self, name: &str, default: f32) -> f32 {
        match self.attr(name) {
            Some(Attr::Float(f)) => *f,
            _ => default,
        }
    }

    pub fn ints(&self, name: &str) -> Option<&[i64]> {
        match self.attr(name) {
            Some(Attr::Ints(v)) => Some(v),
            _ => None,
        }
    }

    /// `op 'name'` for messages.
    pub fn label(&self) -> String {
        if self.name.is_empty() {
            format!("{} node", self.op)
        } else {
            format!("{} node '{}'", self.op, self.name)
        }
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

    fn varint(&mut self) -> Decode<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.buf.get(self.at).ok_or("truncated protobuf (varint)")?;
            self.at += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err("malformed protobuf varint".into())
    }

    fn take(&mut self, n: usize) -> Decode<&'a [u8]> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or("truncated protobuf field")?;
        let s = &self.buf[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn next(&mut self) -> Decode<Option<(u32, Field<'a>)>> {
        if self.at >= self.buf.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let number = (key >> 3) as u32;
        let field = match key & 7 {
            0 => Field::Varint(self.varint()?),
            1 => Field::Fixed64(u64::from_le_bytes(
                self.take(8)?.try_into().unwrap_or([0; 8]),
            )),
            2 => {
                let n = self.varint()? as usize;
                Field::Bytes(self.take(n)?)
            }
            5 => Field::Fixed32(u32::from_le_bytes(
                self.take(4)?.try_into().unwrap_or([0; 4]),
            )),
            w => return Err(format!("unsupported protobuf wire type {w}")),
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
            while r.at < b.len() {
                out.push(r.varint()? as i64);
            }
        }
        _ => return Err("expected varints".into()),
    }
    Ok(())
}

/// Repeated floats, packed or not.
fn push_floats(field: Field<'_>, out: &mut Vec<f32>) -> Decode<()> {
    match field {
        Field::Fixed32(v) => out.push(f32::from_bits(v)),
        Field::Bytes(b) => out.extend(
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
        ),
        _ => return Err("expected floats".into()),
    }
    Ok(())
}

fn push_doubles(field: Field<'_>, out: &mut Vec<f64>) -> Decode<()> {
    match field {
        Field::Fixed64(v) => out.push(f64::from_bits(v)),
        Field::Bytes(b) => out.extend(
            b.chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))),
        ),
        _ => return Err("expected doubles".into()),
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
    model.graph = graph.ok_or("the model has no graph")?;
    Ok(model)
}

fn parse_graph(bytes: &[u8]) -> Decode<Graph> {
    let mut r = Reader::new(bytes);
    let mut g = Graph::default();
    while let Some((n, f)) = r.next()? {
        match (n, f) {
            (1, Field::Bytes(b)) => g.nodes.push(parse_node(b)?),
            (5, Field::Bytes(b)) => g.initializers.push(parse_tensor(b)?),
            (11, Field::Bytes(b)) => g.inputs.push(value_info_name(b)?),
            (12, Field::Bytes(b)) => g.outputs.push(value_info_name(b)?),
            (15, Field::Bytes(_)) => return Err("sparse initializers are not supported".into()),
            _ => {}
        }
    }
    Ok(g)
}

fn value_info_name(bytes: &[u8]) -> Decode<String> {
    let mut r = Reader::new(bytes);
    while let Some((n, f)) = r.next()? {
        if let (1, Field::Bytes(b)) = (n, f) {
            return Ok(string(b));
        }
    }
    Ok(String::new())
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
            (6, _) | (11, _) => other = Some("graph"),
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
        4 => Attr::Tensor(t.ok_or("tensor attribute without a tensor")?),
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
            _ => Attr::Unsupported("empty"),
        },
    };
    Ok((name, attr))
}

/// TensorProto → (name, tensor).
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
    if external {
        return Err(format!(
            "tensor '{name}' is stored as external data (bundles hold one file)"
        ));
    }
    let shape: Vec<usize> = dims
        .iter()
        .map(|&d| usize::try_from(d).map_err(|_| format!("tensor '{name}' has dimension {d}")))
        .collect::<Decode<_>>()?;
    let count: usize = shape.iter().product();
    let bad = |what: &str| format!("tensor '{name}': {what}");
    // TensorProto.DataType: FLOAT 1, UINT8 2, INT8 3, INT32 6, INT64 7, BOOL 9, DOUBLE 11.
    let t = match dtype {
        1 => {
            let data = match raw {
                Some(b) => b
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
                None => floats,
            };
            Tensor::f32(shape, data)
        }
        11 => {
            let data: Vec<f32> = match raw {
                Some(b) => b
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32)
                    .collect(),
                None => doubles.iter().map(|&d| d as f32).collect(),
            };
            Tensor::f32(shape, data)
        }
        7 => {
            let data = match raw {
                Some(b) => b
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                    .collect(),
                None => ints,
            };
            Tensor::i64(shape, data)
        }
        6 | 3 | 2 | 5 | 4 | 12 => {
            let width = match dtype {
                6 | 12 => 4,
                5 | 4 => 2,
                _ => 1,
            };
            let signed = matches!(dtype, 6 | 3 | 5);
            let data = match raw {
                Some(b) => b
                    .chunks_exact(width)
                    .map(|c| {
                        let mut v = 0i64;
                        for (k, byte) in c.iter().enumerate() {
                            v |= i64::from(*byte) << (8 * k);
                        }
                        if signed && width < 8 {
                            let bits = 8 * width as u32;
                            (v << (64 - bits)) >> (64 - bits)
                        } else {
                            v
                        }
                    })
                    .collect(),
                None => ints,
            };
            Tensor::i64(shape, data)
        }
        9 => {
            let data = match raw {
                Some(b) => b.iter().map(|&x| x != 0).collect(),
                None => ints.iter().map(|&x| x != 0).collect(),
            };
            Tensor::bool(shape, data)
        }
        other => return Err(bad(&format!("element type {other} is not supported"))),
    }
    .map_err(|e| bad(&e))?;
    if t.len() != count {
        return Err(bad(&format!(
            "{} values for shape {:?}",
            t.len(),
            t.shape()
        )));
    }
    Ok((name, t))
}
