//! The native backend's tensors: a shape and f32, i64 or bool data, row-major.

/// Element type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    F32,
    I64,
    Bool,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Data {
    F32(Vec<f32>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
}

/// A dense tensor. `Default` is an empty f32 tensor and allocates nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Data,
}

impl Default for Tensor {
    fn default() -> Self {
        Tensor {
            shape: Vec::new(),
            data: Data::F32(Vec::new()),
        }
    }
}

fn checked(shape: &[usize], len: usize) -> Result<(), String> {
    let n: usize = shape.iter().product();
    if n == len {
        Ok(())
    } else {
        Err(format!("{len} values for shape {shape:?}"))
    }
}

impl Tensor {
    pub fn f32(shape: Vec<usize>, data: Vec<f32>) -> Result<Tensor, String> {
        checked(&shape, data.len())?;
        Ok(Tensor {
            shape,
            data: Data::F32(data),
        })
    }

    pub fn i64(shape: Vec<usize>, data: Vec<i64>) -> Result<Tensor, String> {
        checked(&shape, data.len())?;
        Ok(Tensor {
            shape,
            data: Data::I64(data),
        })
    }

    pub fn bool(shape: Vec<usize>, data: Vec<bool>) -> Result<Tensor, String> {
        checked(&shape, data.len())?;
        Ok(Tensor {
            shape,
            data: Data::Bool(data),
        })
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    pub fn rank(&self) -> usize {
        self.shape.len()
    }

    pub fn len(&self) -> usize {
        match &self.data {
            Data::F32(v) => v.len(),
            Data::I64(v) => v.len(),
            Data::Bool(v) => v.len(),
        }
    }

    pub fn dtype(&self) -> DType {
        match &self.data {
            Data::F32(_) => DType::F32,
            Data::I64(_) => DType::I64,
            Data::Bool(_) => DType::Bool,
        }
    }

    pub fn as_f32(&self) -> Result<&[f32], String> {
        match &self.data {
            Data::F32(v) => Ok(v),
            _ => Err(format!("expected f32 data, got {:?}", self.dtype())),
        }
    }

    pub fn as_i64(&self) -> Result<&[i64], String> {
        match &self.data {
            Data::I64(v) => Ok(v),
            _ => Err(format!("expected i64 data, got {:?}", self.dtype())),
        }
    }

    pub fn as_bool(&self) -> Result<&[bool], String> {
        match &self.data {
            Data::Bool(v) => Ok(v),
            _ => Err(format!("expected bool data, got {:?}", self.dtype())),
        }
    }

    /// Sets the shape (reusing the shape's allocation).
    pub fn set_shape(&mut self, shape: &[usize]) {
        self.shape.clear();
        self.shape.extend_from_slice(shape);
    }

    /// Makes this an f32 tensor of `shape` (contents unspecified) and returns its data;
    /// allocates only when the capacity is too small or the type changes.
    pub fn f32_mut(&mut self, shape: &[usize]) -> &mut [f32] {
        let n: usize = shape.iter().product();
        self.set_shape(shape);
        if !matches!(self.data, Data::F32(_)) {
            self.data = Data::F32(Vec::new());
        }
        match &mut self.data {
            Data::F32(v) => {
                v.resize(n, 0.0);
                v
            }
            _ => unreachable!("set just above"),
        }
    }

    pub fn i64_mut(&mut self, shape: &[usize]) -> &mut [i64] {
        let n: usize = shape.iter().product();
        self.set_shape(shape);
        if !matches!(self.data, Data::I64(_)) {
            self.data = Data::I64(Vec::new());
        }
        match &mut self.data {
            Data::I64(v) => {
                v.resize(n, 0);
                v
            }
            _ => unreachable!("set just above"),
        }
    }

    pub fn bool_mut(&mut self, shape: &[usize]) -> &mut [bool] {
        let n: usize = shape.iter().product();
        self.set_shape(shape);
        if !matches!(self.data, Data::Bool(_)) {
            self.data = Data::Bool(Vec::new());
        }
        match &mut self.data {
            Data::Bool(v) => {
                v.resize(n, false);
                v
            }
            _ => unreachable!("set just above"),
        }
    }

    /// The values as i64 (shape-like inputs: i64, or bool).
    pub fn ints(&self) -> Result<Vec<i64>, String> {
        match &self.data {
            Data::I64(v) => Ok(v.clone()),
            Data::Bool(v) => Ok(v.iter().map(|&b| i64::from(b)).collect()),
            Data::F32(_) => Err("expected an integer tensor".into()),
        }
    }

    /// Copies `src` into this tensor (reusing allocations).
    pub fn assign(&mut self, src: &Tensor) {
        match &src.data {
            Data::F32(v) => self.f32_mut(&src.shape).copy_from_slice(v),
            Data::I64(v) => self.i64_mut(&src.shape).copy_from_slice(v),
            Data::Bool(v) => self.bool_mut(&src.shape).copy_from_slice(v),
        }
    }

    /// The fraction of non-zero values (f32 tensors).
    pub fn density(&self) -> f64 {
        match &self.data {
            Data::F32(v) if !v.is_empty() => {
                v.iter().filter(|x| **x != 0.0).count() as f64 / v.len() as f64
            }
            _ => 1.0,
        }
    }
}

/// Largest tensor rank the native backend handles.
pub const MAX_RANK: usize = 8;

/// A shape (or strides, or axes) on the stack: what the operators compute per run without
/// allocating. Derefs to `[usize]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    d: [usize; MAX_RANK],
    n: usize,
}

impl Dims {
    pub const fn new() -> Dims {
        Dims {
            d: [0; MAX_RANK],
            n: 0,
        }
    }

    pub fn from_slice(s: &[usize]) -> Result<Dims, String> {
        let mut d = Dims::new();
        for &v in s {
            d.push(v)?;
        }
        Ok(d)
    }

    pub fn push(&mut self, v: usize) -> Result<(), String> {
        if self.n == MAX_RANK {
            return Err(format!("rank above {MAX_RANK}"));
        }
        self.d[self.n] = v;
        self.n += 1;
        Ok(())
    }

    pub fn filled(n: usize, v: usize) -> Result<Dims, String> {
        if n > MAX_RANK {
            return Err(format!("rank {n} above {MAX_RANK}"));
        }
        let mut d = Dims::new();
        d.d[..n].fill(v);
        d.n = n;
        Ok(d)
    }
}

impl Default for Dims {
    fn default() -> Self {
        Dims::new()
    }
}

impl std::ops::Deref for Dims {
    type Target = [usize];
    fn deref(&self) -> &[usize] {
        &self.d[..self.n]
    }
}

impl std::ops::DerefMut for Dims {
    fn deref_mut(&mut self) -> &mut [usize] {
        &mut self.d[..self.n]
    }
}

/// Row-major strides of `shape` (rank at most [`MAX_RANK`]; beyond it, empty).
pub fn strides(shape: &[usize]) -> Dims {
    let Ok(mut s) = Dims::filled(shape.len(), 1) else {
        return Dims::new();
    };
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}
