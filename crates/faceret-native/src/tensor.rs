//! The native backend's tensors: a shape and f32, i64 or bool data, row-major.
//!
//! Every tensor keeps one invariant, checked wherever one is made or resized: its rank is at
//! most [`MAX_RANK`], its data length is the product of its shape, and that product (of the
//! non-zero dimensions, so that every partial product fits too) holds at most [`MAX_BYTES`]
//! bytes. Operators can then index with plain shape arithmetic: nothing overflows, and a
//! model that asks for more memory gets an error, not an abort.

use crate::error::{NativeError, NativeResult};

/// Largest tensor rank the native backend handles.
pub const MAX_RANK: usize = 8;

/// Largest tensor, in bytes (1 GiB: 2^28 f32 values). A bundle's largest tensor is a few
/// million values (a batch of 64 frames of a paper graph: 5.5 M).
pub const MAX_BYTES: usize = 1 << 30;

/// Element type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    F32,
    I64,
    Bool,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::I64 => 8,
            DType::Bool => 1,
        }
    }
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
    pub(crate) shape: Vec<usize>,
    pub(crate) data: Data,
}

impl Default for Tensor {
    fn default() -> Self {
        Tensor {
            shape: Vec::new(),
            data: Data::F32(Vec::new()),
        }
    }
}

/// The number of values of `shape` with elements of `size` bytes, checked against the
/// invariant of the module docs.
pub fn element_count_of(shape: &[usize], size: usize) -> NativeResult<usize> {
    if shape.len() > MAX_RANK {
        return Err(NativeError::limit(format!(
            "shape {shape:?}: rank {} is above {MAX_RANK}",
            shape.len()
        )));
    }
    let cap = MAX_BYTES / size.max(1);
    let mut nonzero = 1usize;
    let mut empty = false;
    for &d in shape {
        if d == 0 {
            empty = true;
            continue;
        }
        nonzero = nonzero
            .checked_mul(d)
            .filter(|&n| n <= cap)
            .ok_or_else(|| {
                NativeError::limit(format!(
                    "shape {shape:?} holds more than {cap} values (the native backend's limit)"
                ))
            })?;
    }
    Ok(if empty { 0 } else { nonzero })
}

/// The number of values of `shape` (checked as f32 values, the common case for shapes of
/// intermediate results).
pub fn element_count(shape: &[usize]) -> NativeResult<usize> {
    element_count_of(shape, 4)
}

/// An element type of [`Tensor`], for code written once for all three.
pub trait Elem: Copy + Default + PartialEq + std::fmt::Debug + 'static {
    const DTYPE: DType;
    fn slice(d: &Data) -> Option<&[Self]>;
    fn vec_mut(d: &mut Data) -> Option<&mut Vec<Self>>;
    fn wrap(v: Vec<Self>) -> Data;
}

macro_rules! elem {
    ($t:ty, $variant:ident) => {
        impl Elem for $t {
            const DTYPE: DType = DType::$variant;
            fn slice(d: &Data) -> Option<&[Self]> {
                match d {
                    Data::$variant(v) => Some(v),
                    _ => None,
                }
            }
            fn vec_mut(d: &mut Data) -> Option<&mut Vec<Self>> {
                match d {
                    Data::$variant(v) => Some(v),
                    _ => None,
                }
            }
            fn wrap(v: Vec<Self>) -> Data {
                Data::$variant(v)
            }
        }
    };
}
elem!(f32, F32);
elem!(i64, I64);
elem!(bool, Bool);

/// Runs `$body` with `$T` the element type of tensor `$t` (a dtype-generic block).
macro_rules! with_elem {
    ($dtype:expr, $T:ident => $body:expr) => {
        match $dtype {
            $crate::tensor::DType::F32 => {
                type $T = f32;
                $body
            }
            $crate::tensor::DType::I64 => {
                type $T = i64;
                $body
            }
            $crate::tensor::DType::Bool => {
                type $T = bool;
                $body
            }
        }
    };
}
pub(crate) use with_elem;

impl Tensor {
    /// A tensor of `shape` holding `data` (their sizes must agree).
    pub fn new<T: Elem>(shape: Vec<usize>, data: Vec<T>) -> NativeResult<Tensor> {
        let n = element_count_of(&shape, std::mem::size_of::<T>())?;
        if n != data.len() {
            return Err(NativeError::shape(format!(
                "{} values for shape {shape:?}",
                data.len()
            )));
        }
        Ok(Tensor {
            shape,
            data: T::wrap(data),
        })
    }

    pub fn f32(shape: Vec<usize>, data: Vec<f32>) -> NativeResult<Tensor> {
        Tensor::new(shape, data)
    }

    pub fn i64(shape: Vec<usize>, data: Vec<i64>) -> NativeResult<Tensor> {
        Tensor::new(shape, data)
    }

    pub fn bool(shape: Vec<usize>, data: Vec<bool>) -> NativeResult<Tensor> {
        Tensor::new(shape, data)
    }

    /// A zero-filled tensor.
    pub fn zeros(dtype: DType, shape: &[usize]) -> NativeResult<Tensor> {
        let mut t = Tensor::default();
        with_elem!(dtype, T => { t.make::<T>(shape)?; });
        Ok(t)
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    pub fn data(&self) -> &Data {
        &self.data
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

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The bytes its data takes.
    pub fn bytes(&self) -> usize {
        self.len() * self.dtype().size()
    }

    pub fn dtype(&self) -> DType {
        match &self.data {
            Data::F32(_) => DType::F32,
            Data::I64(_) => DType::I64,
            Data::Bool(_) => DType::Bool,
        }
    }

    /// The values as `T`, or an error naming both types.
    pub fn view<T: Elem>(&self) -> NativeResult<&[T]> {
        T::slice(&self.data).ok_or_else(|| {
            NativeError::operand(format!(
                "expected {:?} data, got {:?}",
                T::DTYPE,
                self.dtype()
            ))
        })
    }

    pub fn as_f32(&self) -> NativeResult<&[f32]> {
        self.view()
    }

    pub fn as_i64(&self) -> NativeResult<&[i64]> {
        self.view()
    }

    pub fn as_bool(&self) -> NativeResult<&[bool]> {
        self.view()
    }

    /// Makes this a `T` tensor of `shape` (contents unspecified) and returns its data;
    /// allocates only when the capacity is too small or the type changes. A shape over the
    /// limits is an error and leaves the tensor as it was.
    pub fn make<T: Elem>(&mut self, shape: &[usize]) -> NativeResult<&mut [T]> {
        let n = element_count_of(shape, std::mem::size_of::<T>())?;
        self.shape.clear();
        self.shape.extend_from_slice(shape);
        if T::vec_mut(&mut self.data).is_none() {
            self.data = T::wrap(Vec::new());
        }
        match T::vec_mut(&mut self.data) {
            Some(v) => {
                v.resize(n, T::default());
                Ok(v)
            }
            None => Err(NativeError::internal("tensor type")),
        }
    }

    pub fn f32_mut(&mut self, shape: &[usize]) -> NativeResult<&mut [f32]> {
        self.make(shape)
    }

    pub fn i64_mut(&mut self, shape: &[usize]) -> NativeResult<&mut [i64]> {
        self.make(shape)
    }

    pub fn bool_mut(&mut self, shape: &[usize]) -> NativeResult<&mut [bool]> {
        self.make(shape)
    }

    /// Copies `src` into this tensor (reusing allocations).
    pub fn assign(&mut self, src: &Tensor) -> NativeResult<()> {
        with_elem!(src.dtype(), T => {
            let v = src.view::<T>()?;
            self.make::<T>(&src.shape)?.copy_from_slice(v);
        });
        Ok(())
    }

    /// Whether the data length is the product of the shape (after a buffer moved in).
    pub fn is_consistent(&self) -> bool {
        element_count_of(&self.shape, self.dtype().size()).is_ok_and(|n| n == self.len())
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

    pub fn from_slice(s: &[usize]) -> NativeResult<Dims> {
        let mut d = Dims::new();
        for &v in s {
            d.push(v)?;
        }
        Ok(d)
    }

    pub fn push(&mut self, v: usize) -> NativeResult<()> {
        if self.n == MAX_RANK {
            return Err(NativeError::limit(format!("rank above {MAX_RANK}")));
        }
        self.d[self.n] = v;
        self.n += 1;
        Ok(())
    }

    pub fn filled(n: usize, v: usize) -> NativeResult<Dims> {
        if n > MAX_RANK {
            return Err(NativeError::limit(format!("rank {n} above {MAX_RANK}")));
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

/// Row-major strides of `shape` (rank at most [`MAX_RANK`]; beyond it, empty). Callers pass
/// the shape of a tensor, whose products fit (module docs).
pub fn strides(shape: &[usize]) -> Dims {
    let Ok(mut s) = Dims::filled(shape.len(), 1) else {
        return Dims::new();
    };
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1].saturating_mul(shape[i + 1]);
    }
    s
}

/// The product of `dims`, saturating (callers pass parts of a tensor's shape, which fit).
pub fn product(dims: &[usize]) -> usize {
    dims.iter().fold(1usize, |a, &d| a.saturating_mul(d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_over_the_limit_are_errors() {
        assert!(element_count(&[1 << 61, 8]).is_err());
        assert!(element_count(&[0, 1 << 40, 1 << 40]).is_err());
        assert_eq!(element_count(&[0, 7]).unwrap(), 0);
        assert_eq!(element_count(&[3, 4]).unwrap(), 12);
        assert!(element_count(&[1; 9]).is_err());
        assert!(Tensor::f32(vec![1 << 61, 8], vec![]).is_err());
        let mut t = Tensor::default();
        assert!(t.f32_mut(&[1 << 20, 1 << 20]).is_err());
        assert!(t.i64_mut(&[1 << 28]).is_err());
        assert_eq!(t.f32_mut(&[2, 3]).unwrap().len(), 6);
    }
}
