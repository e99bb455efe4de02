//! Numpy broadcasting: the output shape of operands, and a walk over the output's elements
//! with every operand's matching index. Every operand shape is checked against the output
//! shape first, so the indices handed out are in bounds.

use super::OpResult;
use crate::error::{NativeError, NativeResult};
use crate::tensor::{element_count, Dims, MAX_RANK};

/// The numpy broadcast of two shapes.
pub fn broadcast_shape(a: &[usize], b: &[usize]) -> NativeResult<Dims> {
    let r = a.len().max(b.len());
    let mut out = Dims::filled(r, 0)?;
    for i in 0..r {
        let da = if i + a.len() >= r {
            a[i + a.len() - r]
        } else {
            1
        };
        let db = if i + b.len() >= r {
            b[i + b.len() - r]
        } else {
            1
        };
        out[i] = if da == db || db == 1 {
            da
        } else if da == 1 {
            db
        } else {
            return Err(NativeError::shape(format!(
                "shapes {a:?} and {b:?} do not broadcast"
            )));
        };
    }
    Ok(out)
}

/// Strides of `shape` seen through the broadcast `to` (0 on broadcast dimensions), in a
/// rank-`to.len()` stack array; an error unless `shape` broadcasts to `to`.
pub fn broadcast_strides(shape: &[usize], to: &[usize]) -> NativeResult<[usize; MAX_RANK]> {
    let r = to.len();
    if r > MAX_RANK || shape.len() > r {
        return Err(NativeError::shape(format!(
            "shape {shape:?} does not broadcast to {to:?}"
        )));
    }
    let mut s = [0usize; MAX_RANK];
    let off = r - shape.len();
    let mut acc = 1usize;
    for i in (0..shape.len()).rev() {
        let d = shape[i];
        if d != 1 && d != to[i + off] {
            return Err(NativeError::shape(format!(
                "shape {shape:?} does not broadcast to {to:?}"
            )));
        }
        s[i + off] = if d == 1 { 0 } else { acc };
        acc = acc.saturating_mul(d);
    }
    Ok(s)
}

/// Calls `f(out_index, [operand indices])` for every element of the output shape `osh`,
/// each operand `ins[k]` broadcast to it.
pub fn for_each<const K: usize>(
    ins: [&[usize]; K],
    osh: &[usize],
    mut f: impl FnMut(usize, [usize; K]),
) -> OpResult {
    let n = element_count(osh)?;
    if n == 0 {
        return Ok(());
    }
    let mut st = [[0usize; MAX_RANK]; K];
    for (s, shape) in st.iter_mut().zip(ins) {
        *s = broadcast_strides(shape, osh)?;
    }
    let r = osh.len();
    if r == 0 {
        f(0, [0; K]);
        return Ok(());
    }
    let inner = osh[r - 1];
    let step: [usize; K] = std::array::from_fn(|k| st[k][r - 1]);
    let mut idx = [0usize; MAX_RANK];
    let mut pos = [0usize; K];
    let mut o = 0usize;
    loop {
        for j in 0..inner {
            f(o + j, std::array::from_fn(|k| pos[k] + j * step[k]));
        }
        o += inner;
        if o >= n {
            return Ok(());
        }
        // advance the odometer over the outer dimensions
        let mut d = r - 1;
        loop {
            if d == 0 {
                return Ok(());
            }
            d -= 1;
            idx[d] += 1;
            for k in 0..K {
                pos[k] += st[k][d];
            }
            if idx[d] < osh[d] {
                break;
            }
            for k in 0..K {
                pos[k] -= st[k][d] * idx[d];
            }
            idx[d] = 0;
        }
    }
}

/// How `b` broadcasts against `a` (when the output has `a`'s shape).
pub enum Pattern {
    Same,
    Scalar,
    /// `b` repeats every `len` elements (it matches `a`'s trailing dimensions).
    Suffix(usize),
    /// each `b` value covers `inner` consecutive elements (it matches `a`'s leading
    /// dimensions, then 1s).
    Prefix(usize),
    General,
}

pub fn pattern(a: &[usize], b: &[usize]) -> Pattern {
    if a == b {
        return Pattern::Same;
    }
    let bn: usize = b.iter().product();
    if bn == 1 {
        return Pattern::Scalar;
    }
    // strip leading 1s of b
    let lead = b.iter().take_while(|&&d| d == 1).count();
    let bt = &b[lead..];
    if bt.len() <= a.len() && a[a.len() - bt.len()..] == *bt {
        return Pattern::Suffix(bn);
    }
    // b = a's leading dims followed by 1s (same rank)
    if b.len() == a.len() {
        let k = b.iter().rposition(|&d| d != 1).map_or(0, |p| p + 1);
        if b[..k] == a[..k] {
            return Pattern::Prefix(a[k..].iter().product());
        }
    }
    Pattern::General
}

/// `out = f(a, b)` elementwise with broadcasting; `osh` is the broadcast of both shapes and
/// `out` holds its elements. The common patterns (same shape, a scalar, a bias row, a
/// per-row factor) run as plain loops.
pub fn binary<T: Copy, U: Copy>(
    (a, ash): (&[T], &[usize]),
    (b, bsh): (&[T], &[usize]),
    (out, osh): (&mut [U], &[usize]),
    f: impl Fn(T, T) -> U,
) -> OpResult {
    if ash == osh {
        match pattern(ash, bsh) {
            Pattern::Same => {
                for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
                    *o = f(x, y);
                }
                return Ok(());
            }
            Pattern::Scalar if !b.is_empty() => {
                let y = b[0];
                for (o, &x) in out.iter_mut().zip(a) {
                    *o = f(x, y);
                }
                return Ok(());
            }
            Pattern::Suffix(len) if len > 0 => {
                for (oc, ac) in out.chunks_exact_mut(len).zip(a.chunks_exact(len)) {
                    for ((o, &x), &y) in oc.iter_mut().zip(ac).zip(b) {
                        *o = f(x, y);
                    }
                }
                return Ok(());
            }
            Pattern::Prefix(inner) if inner > 0 => {
                for ((oc, ac), &y) in out
                    .chunks_exact_mut(inner)
                    .zip(a.chunks_exact(inner))
                    .zip(b)
                {
                    for (o, &x) in oc.iter_mut().zip(ac) {
                        *o = f(x, y);
                    }
                }
                return Ok(());
            }
            _ => {}
        }
    }
    if bsh == osh {
        match pattern(bsh, ash) {
            Pattern::Scalar if !a.is_empty() => {
                let x = a[0];
                for (o, &y) in out.iter_mut().zip(b) {
                    *o = f(x, y);
                }
                return Ok(());
            }
            Pattern::Suffix(len) if len > 0 => {
                for (oc, bc) in out.chunks_exact_mut(len).zip(b.chunks_exact(len)) {
                    for ((o, &y), &x) in oc.iter_mut().zip(bc).zip(a) {
                        *o = f(x, y);
                    }
                }
                return Ok(());
            }
            _ => {}
        }
    }
    for_each([ash, bsh], osh, |o, [i, j]| out[o] = f(a[i], b[j]))
}
