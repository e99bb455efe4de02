//! Operators that move data or compute shapes: reshapes, `Transpose`, `Gather`, `Concat`,
//! `Slice`, `Expand`, `Shape`, `Range`, `ConstantOfShape`. Every index they compute from a
//! model's values (axes, indices, starts and ends) is checked or clamped before use.

use super::broadcast::{self, broadcast_shape};
use super::{norm_axis, optional, Ints, OpResult, SliceAttrs};
use crate::error::{NativeError, NativeResult};
use crate::tensor::{
    element_count, product, strides, with_elem, Data, Dims, Elem, Tensor, MAX_RANK,
};

/// The shape a Reshape's `spec` gives `input` (0 copies a dimension unless `allowzero`,
/// −1 is inferred).
pub fn reshape_target(input: &[usize], spec: &[i64], allowzero: bool) -> NativeResult<Dims> {
    let total = element_count(input)?;
    let mut shape = Dims::new();
    let mut infer = None;
    for (i, &d) in spec.iter().enumerate() {
        match d {
            -1 => {
                if infer.replace(i).is_some() {
                    return Err(NativeError::shape("Reshape: more than one -1"));
                }
                shape.push(1)?;
            }
            0 if !allowzero => shape.push(
                *input
                    .get(i)
                    .ok_or_else(|| NativeError::shape("Reshape: 0 past the input rank"))?,
            )?,
            d if d < 0 => return Err(NativeError::shape(format!("Reshape: dimension {d}"))),
            d => shape.push(
                usize::try_from(d)
                    .map_err(|_| NativeError::shape(format!("Reshape: dimension {d}")))?,
            )?,
        }
    }
    if let Some(i) = infer {
        let mut known = 1usize;
        for (j, &d) in shape.iter().enumerate() {
            if j != i {
                known = known.checked_mul(d).ok_or_else(|| {
                    NativeError::limit(format!("Reshape: shape {spec:?} is too large"))
                })?;
            }
        }
        if known == 0 || total % known != 0 {
            return Err(NativeError::shape(format!(
                "Reshape: {input:?} cannot become {spec:?}"
            )));
        }
        shape[i] = total / known;
    }
    if element_count(&shape).ok() != Some(total) {
        return Err(NativeError::shape(format!(
            "Reshape: {input:?} cannot become {spec:?}"
        )));
    }
    Ok(shape)
}

pub fn reshape(data: &Tensor, spec: &Tensor, allowzero: bool, out: &mut Tensor) -> OpResult {
    let spec = Ints::of_tensor(spec)?;
    let shape = reshape_target(data.shape(), &spec, allowzero)?;
    copy_reshaped(data, &shape, out)
}

/// `data`'s values under another shape of the same size.
pub fn copy_reshaped(data: &Tensor, shape: &[usize], out: &mut Tensor) -> OpResult {
    if element_count(shape).ok() != Some(data.len()) {
        return Err(NativeError::shape(format!(
            "cannot view {:?} as {shape:?}",
            data.shape()
        )));
    }
    with_elem!(data.dtype(), T => {
        let v = data.view::<T>()?;
        out.make::<T>(shape)?.copy_from_slice(v);
    });
    Ok(())
}

pub fn unsqueeze(data: &Tensor, axes: &[i64], out: &mut Tensor) -> OpResult {
    let r = data.rank() + axes.len();
    if r > MAX_RANK {
        return Err(NativeError::shape(format!("Unsqueeze to rank {r}")));
    }
    let mut is_new = [false; MAX_RANK];
    for &a in axes {
        let a = norm_axis(a, r)?;
        if std::mem::replace(&mut is_new[a], true) {
            return Err(NativeError::shape(format!(
                "Unsqueeze: axis {a} given twice"
            )));
        }
    }
    let mut shape = Dims::new();
    let mut src = data.shape().iter();
    for &new in is_new.iter().take(r) {
        shape.push(if new {
            1
        } else {
            *src.next()
                .ok_or_else(|| NativeError::shape("Unsqueeze: bad axes"))?
        })?;
    }
    copy_reshaped(data, &shape, out)
}

/// Drops the given axes (each of size 1), or every size-1 axis.
pub fn squeeze(data: &Tensor, axes: Option<&[i64]>, out: &mut Tensor) -> OpResult {
    let r = data.rank();
    let mut drop = [false; MAX_RANK];
    match axes {
        Some(axes) => {
            for &a in axes {
                let a = norm_axis(a, r)?;
                if data.shape()[a] != 1 {
                    return Err(NativeError::shape(format!(
                        "Squeeze: axis {a} of {:?} is not 1",
                        data.shape()
                    )));
                }
                drop[a] = true;
            }
        }
        None => {
            for (d, &n) in drop.iter_mut().zip(data.shape()) {
                *d = n == 1;
            }
        }
    }
    let mut shape = Dims::new();
    for (&d, &dropped) in data.shape().iter().zip(&drop) {
        if !dropped {
            shape.push(d)?;
        }
    }
    copy_reshaped(data, &shape, out)
}

/// Checks that `perm` is a permutation of `0..perm.len()`.
pub fn check_perm(perm: &[i64]) -> OpResult {
    let mut seen = [false; MAX_RANK];
    for &p in perm {
        let i = usize::try_from(p)
            .ok()
            .filter(|&i| i < perm.len())
            .ok_or_else(|| NativeError::shape(format!("perm {perm:?} is not a permutation")))?;
        if std::mem::replace(&mut seen[i], true) {
            return Err(NativeError::shape(format!(
                "perm {perm:?} is not a permutation"
            )));
        }
    }
    Ok(())
}

/// Whether transposing `shape` by `perm` (absent: reversed) leaves the data in the same order:
/// the dimensions longer than 1 keep their relative order.
pub fn keeps_layout(shape: &[usize], perm: Option<&[i64]>) -> bool {
    let r = shape.len();
    let mut last: Option<usize> = None;
    for k in 0..r {
        let p = match perm {
            Some(p) => match p.get(k).and_then(|&v| usize::try_from(v).ok()) {
                Some(v) if v < r => v,
                _ => return false,
            },
            None => r - 1 - k,
        };
        if shape[p] > 1 {
            if last.is_some_and(|l| p < l) {
                return false;
            }
            last = Some(p);
        }
    }
    true
}

pub fn transpose_op(data: &Tensor, perm: Option<&Ints>, out: &mut Tensor) -> OpResult {
    let r = data.rank();
    let mut p = Dims::new();
    match perm {
        Some(perm) => {
            if perm.len() != r {
                return Err(NativeError::shape(format!(
                    "Transpose: perm {:?} for rank {r}",
                    &perm[..]
                )));
            }
            for &v in perm.iter() {
                p.push(v as usize)?; // checked to be a permutation at load
            }
        }
        None => {
            for v in (0..r).rev() {
                p.push(v)?;
            }
        }
    }
    transpose(data, &p, out)
}

/// `out = data` with its dimensions permuted by `perm` (a permutation of `0..rank`).
pub fn transpose(data: &Tensor, perm: &[usize], out: &mut Tensor) -> OpResult {
    let r = data.rank();
    let mut p64 = [0i64; MAX_RANK];
    for (d, &p) in p64.iter_mut().zip(perm) {
        *d = p as i64;
    }
    if perm.len() != r || check_perm(&p64[..perm.len()]).is_err() {
        return Err(NativeError::shape(format!(
            "Transpose: perm {perm:?} for rank {r}"
        )));
    }
    let mut shape = Dims::new();
    for &p in perm {
        shape.push(data.shape()[p])?;
    }
    if keeps_layout(data.shape(), Some(&p64[..r])) {
        return copy_reshaped(data, &shape, out);
    }
    let st = strides(data.shape());
    let mut src = [0usize; MAX_RANK];
    for (i, &p) in perm.iter().enumerate() {
        src[i] = st[p];
    }
    with_elem!(data.dtype(), T => {
        let v = data.view::<T>()?;
        let o = out.make::<T>(&shape)?;
        permute(v, o, &shape, &src);
    });
    Ok(())
}

/// The odometer of `transpose`: `o` in output order, reading `v` at the source strides.
fn permute<T: Copy>(v: &[T], o: &mut [T], shape: &[usize], src: &[usize; MAX_RANK]) {
    let r = shape.len();
    if o.is_empty() || r == 0 {
        o.copy_from_slice(&v[..o.len()]);
        return;
    }
    let inner = shape[r - 1];
    let is = src[r - 1];
    let mut idx = [0usize; MAX_RANK];
    let mut base = 0usize;
    let mut at = 0usize;
    loop {
        for j in 0..inner {
            o[at + j] = v[base + j * is];
        }
        at += inner;
        if at >= o.len() {
            return;
        }
        let mut d = r - 1;
        loop {
            if d == 0 {
                return;
            }
            d -= 1;
            idx[d] += 1;
            base += src[d];
            if idx[d] < shape[d] {
                break;
            }
            base -= src[d] * idx[d];
            idx[d] = 0;
        }
    }
}

pub fn gather(data: &Tensor, indices: &Tensor, axis: i64, out: &mut Tensor) -> OpResult {
    let axis = norm_axis(axis, data.rank())?;
    let idx = indices.as_i64()?;
    let ds = data.shape();
    let dim = ds[axis];
    let outer = product(&ds[..axis]);
    let inner = product(&ds[axis + 1..]);
    let mut shape = Dims::new();
    for &d in ds[..axis]
        .iter()
        .chain(indices.shape())
        .chain(&ds[axis + 1..])
    {
        shape.push(d)?;
    }
    if let Some(&i) = idx.iter().find(|&&i| i >= dim as i64 || i < -(dim as i64)) {
        return Err(NativeError::shape(format!(
            "Gather: index {i} is out of range for {dim}"
        )));
    }
    with_elem!(data.dtype(), T => {
        let v = data.view::<T>()?;
        let o = out.make::<T>(&shape)?;
        match inner {
            1 => gather_rows::<1, T>(v, o, idx, outer, dim),
            2 => gather_rows::<2, T>(v, o, idx, outer, dim),
            3 => gather_rows::<3, T>(v, o, idx, outer, dim),
            4 => gather_rows::<4, T>(v, o, idx, outer, dim),
            _ => gather_any(v, o, idx, outer, dim, inner),
        }
    });
    Ok(())
}

/// An index checked to be in `-dim..dim`, as a row.
#[inline(always)]
fn row(i: i64, dim: usize) -> usize {
    (if i < 0 { i + dim as i64 } else { i }) as usize
}

/// Gather of rows of `K` elements (small: a memcpy per row would dominate).
fn gather_rows<const K: usize, T: Copy>(
    v: &[T],
    o: &mut [T],
    idx: &[i64],
    outer: usize,
    dim: usize,
) {
    let mut dst = o.chunks_exact_mut(K);
    for b in 0..outer {
        let block = &v[b * dim * K..(b + 1) * dim * K];
        for (&i, d) in idx.iter().zip(&mut dst) {
            let s = row(i, dim) * K;
            d.copy_from_slice(&block[s..s + K]);
        }
    }
}

fn gather_any<T: Copy>(v: &[T], o: &mut [T], idx: &[i64], outer: usize, dim: usize, inner: usize) {
    if inner == 0 {
        return;
    }
    let mut dst = o.chunks_exact_mut(inner);
    for b in 0..outer {
        for (&i, d) in idx.iter().zip(&mut dst) {
            let s = (b * dim + row(i, dim)) * inner;
            d.copy_from_slice(&v[s..s + inner]);
        }
    }
}

pub fn concat(ins: &[Option<&Tensor>], axis: i64, out: &mut Tensor) -> OpResult {
    let mut parts = ins.iter().copied().flatten();
    let first = parts
        .next()
        .ok_or_else(|| NativeError::operand("Concat of nothing"))?;
    let axis = norm_axis(axis, first.rank())?;
    let mut shape = Dims::from_slice(first.shape())?;
    shape[axis] = 0;
    for p in ins.iter().copied().flatten() {
        let same = p.rank() == first.rank()
            && p.dtype() == first.dtype()
            && (0..p.rank()).all(|d| d == axis || p.shape()[d] == first.shape()[d]);
        if !same {
            return Err(NativeError::shape(format!(
                "Concat of {:?} {:?} and {:?} {:?} on axis {axis}",
                first.dtype(),
                first.shape(),
                p.dtype(),
                p.shape()
            )));
        }
        shape[axis] = shape[axis].saturating_add(p.shape()[axis]);
    }
    let outer = product(&shape[..axis]);
    with_elem!(first.dtype(), T => {
        let o = out.make::<T>(&shape)?;
        let mut at = 0;
        for i in 0..outer {
            for p in ins.iter().copied().flatten() {
                let v = p.view::<T>()?;
                let chunk = product(&p.shape()[axis..]);
                o[at..at + chunk].copy_from_slice(&v[i * chunk..(i + 1) * chunk]);
                at += chunk;
            }
        }
    });
    Ok(())
}

/// Slice: starts, ends, axes, steps from inputs 1–4 (or the attributes of opset < 10).
/// Starts and ends are clamped into the dimension as ONNX specifies, in i128 so that no
/// value of the model overflows.
pub fn slice(ins: &[Option<&Tensor>], attrs: Option<&SliceAttrs>, out: &mut Tensor) -> OpResult {
    let data = optional(ins, 0).ok_or_else(|| NativeError::operand("Slice without data"))?;
    let list = |i: usize| optional(ins, i).map(Ints::of_tensor).transpose();
    let (starts, ends, axes, steps) = match attrs {
        Some(a) => (a.starts, a.ends, a.axes, None),
        None => (
            list(1)?.ok_or_else(|| NativeError::operand("Slice without starts"))?,
            list(2)?.ok_or_else(|| NativeError::operand("Slice without ends"))?,
            list(3)?,
            list(4)?,
        ),
    };
    let n = starts.len();
    if ends.len() != n || axes.is_some_and(|a| a.len() != n) || steps.is_some_and(|s| s.len() != n)
    {
        return Err(NativeError::shape(
            "Slice: starts, ends, axes and steps differ in length",
        ));
    }
    let r = data.rank();
    let mut begin = [0i128; MAX_RANK];
    let mut step = [1i128; MAX_RANK];
    let mut shape = Dims::from_slice(data.shape())?;
    let mut seen = [false; MAX_RANK];
    for k in 0..n {
        let a = norm_axis(axes.map_or(k as i64, |a| a[k]), r)?;
        if std::mem::replace(&mut seen[a], true) {
            return Err(NativeError::shape(format!("Slice: axis {a} given twice")));
        }
        let d = data.shape()[a] as i128;
        let s = i128::from(steps.map_or(1, |s| s[k]));
        if s == 0 {
            return Err(NativeError::shape("Slice: step 0"));
        }
        let wrap = |v: i64| {
            let v = i128::from(v);
            if v < 0 {
                v + d
            } else {
                v
            }
        };
        let (st, en) = if d == 0 {
            (0, 0)
        } else if s > 0 {
            (wrap(starts[k]).clamp(0, d), wrap(ends[k]).clamp(0, d))
        } else {
            (
                wrap(starts[k]).clamp(0, d - 1),
                wrap(ends[k]).clamp(-1, d - 1),
            )
        };
        let len = if s > 0 {
            if en > st {
                (en - st - 1) / s + 1
            } else {
                0
            }
        } else if st > en {
            (st - en - 1) / (-s) + 1
        } else {
            0
        };
        begin[a] = st;
        step[a] = s;
        shape[a] = len as usize; // 0 ≤ len ≤ d
    }
    let st = strides(data.shape());
    let ost = strides(&shape);
    let src = |o: usize| -> usize {
        let mut rem = o;
        let mut at = 0i128;
        for d in 0..r {
            let i = (rem / ost[d]) as i128;
            rem %= ost[d];
            at += (begin[d] + i * step[d]) * st[d] as i128;
        }
        at as usize
    };
    with_elem!(data.dtype(), T => {
        let v = data.view::<T>()?;
        for (k, x) in out.make::<T>(&shape)?.iter_mut().enumerate() {
            *x = v[src(k)];
        }
    });
    Ok(())
}

/// The i64 values of a shape input as dimensions (negative ones are errors).
fn dims_of(t: &Tensor, what: &str) -> NativeResult<Dims> {
    let mut d = Dims::new();
    for &v in Ints::of_tensor(t)?.iter() {
        d.push(
            usize::try_from(v).map_err(|_| NativeError::shape(format!("{what}: dimension {v}")))?,
        )?;
    }
    Ok(d)
}

pub fn expand(data: &Tensor, target: &Tensor, out: &mut Tensor) -> OpResult {
    let target = dims_of(target, "Expand")?;
    let shape = broadcast_shape(data.shape(), &target)?;
    with_elem!(data.dtype(), T => expand_into::<T>(data, &shape, out))
}

fn expand_into<T: Elem>(data: &Tensor, shape: &[usize], out: &mut Tensor) -> OpResult {
    let v = data.view::<T>()?;
    let o = out.make::<T>(shape)?;
    broadcast::for_each([data.shape()], shape, |k, [i]| o[k] = v[i])
}

pub fn shape_of(data: &Tensor, start: i64, end: Option<i64>, out: &mut Tensor) -> OpResult {
    let s = data.shape();
    let r = s.len() as i64;
    let clamp = |v: i64| (if v < 0 { v.saturating_add(r) } else { v }).clamp(0, r) as usize;
    let start = clamp(start);
    let end = clamp(end.unwrap_or(r)).max(start);
    for (o, &d) in out.i64_mut(&[end - start])?.iter_mut().zip(&s[start..end]) {
        *o = d as i64;
    }
    Ok(())
}

pub fn constant_of_shape(shape: &Tensor, value: &Tensor, out: &mut Tensor) -> OpResult {
    let shape = dims_of(shape, "ConstantOfShape")?;
    match value.data() {
        Data::F32(v) => out.f32_mut(&shape)?.fill(v.first().copied().unwrap_or(0.0)),
        Data::I64(v) => out.i64_mut(&shape)?.fill(v.first().copied().unwrap_or(0)),
        Data::Bool(v) => out
            .bool_mut(&shape)?
            .fill(v.first().copied().unwrap_or(false)),
    }
    Ok(())
}

/// A one-value tensor's value.
fn scalar<T: Elem>(t: &Tensor) -> NativeResult<T> {
    match t.view::<T>()? {
        [v] => Ok(*v),
        v => Err(NativeError::shape(format!(
            "Range: an operand of {} values",
            v.len()
        ))),
    }
}

pub fn range(start: &Tensor, limit: &Tensor, delta: &Tensor, out: &mut Tensor) -> OpResult {
    match (start.data(), limit.data(), delta.data()) {
        (Data::I64(_), Data::I64(_), Data::I64(_)) => {
            let (s, l, d) = (
                scalar::<i64>(start)?,
                scalar::<i64>(limit)?,
                scalar::<i64>(delta)?,
            );
            if d == 0 {
                return Err(NativeError::shape("Range: delta 0"));
            }
            let n = ((l as f64 - s as f64) / d as f64).ceil().max(0.0);
            let n = element_count(&[n.min(usize::MAX as f64) as usize])?;
            for (i, o) in out.i64_mut(&[n])?.iter_mut().enumerate() {
                *o = s.wrapping_add((i as i64).wrapping_mul(d));
            }
        }
        (Data::F32(_), Data::F32(_), Data::F32(_)) => {
            let (s, l, d) = (
                scalar::<f32>(start)?,
                scalar::<f32>(limit)?,
                scalar::<f32>(delta)?,
            );
            if d == 0.0 || !(s.is_finite() && l.is_finite() && d.is_finite()) {
                return Err(NativeError::shape(format!(
                    "Range: start {s}, limit {l}, delta {d}"
                )));
            }
            let n = ((l - s) / d).ceil().max(0.0);
            let n = element_count(&[n.min(usize::MAX as f32) as usize])?;
            for (i, o) in out.f32_mut(&[n])?.iter_mut().enumerate() {
                *o = s + i as f32 * d;
            }
        }
        _ => {
            return Err(NativeError::operand(
                "Range: operands of different or unsupported types",
            ))
        }
    }
    Ok(())
}
