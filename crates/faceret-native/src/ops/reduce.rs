//! Reductions over axes: `ReduceSum`, `ReduceMean`, `ReduceL2`, `ReduceMax` (f32).

use super::{broadcast, norm_axis, OpResult};
use crate::tensor::{product, Dims, Tensor, MAX_RANK};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reduce {
    Sum,
    Mean,
    L2,
    Max,
}

impl Reduce {
    /// Reduces `data` over `axes` (none or empty: all, or nothing with
    /// `noop_with_empty_axes`).
    pub fn run(
        self,
        data: &Tensor,
        axes: Option<&[i64]>,
        keepdims: bool,
        noop_with_empty_axes: bool,
        out: &mut Tensor,
    ) -> OpResult {
        let r = data.rank();
        let ds = data.shape();
        let mut reduced = [false; MAX_RANK];
        match axes {
            Some(a) if !a.is_empty() => {
                for &x in a {
                    reduced[norm_axis(x, r)?] = true;
                }
            }
            _ if noop_with_empty_axes => return out.assign(data),
            _ => reduced[..r].iter_mut().for_each(|v| *v = true),
        }
        let mut shape = Dims::new();
        let mut kept = Dims::new();
        for (d, &red) in reduced.iter().enumerate().take(r) {
            if red {
                if keepdims {
                    shape.push(1)?;
                }
                kept.push(1)?;
            } else {
                shape.push(ds[d])?;
                kept.push(ds[d])?;
            }
        }
        let v = data.as_f32()?;
        let count = product(ds) / product(&kept).max(1);
        let (init, f): (f32, fn(f32, f32) -> f32) = match self {
            Reduce::Max => (f32::NEG_INFINITY, f32::max),
            Reduce::L2 => (0.0, |a, b| a + b * b),
            Reduce::Sum | Reduce::Mean => (0.0, |a, b| a + b),
        };
        let o = out.f32_mut(&shape)?;
        o.fill(init);
        let single = (0..r).filter(|&d| reduced[d]).count() == 1;
        if let Some(a) = (0..r).find(|&d| reduced[d] && single) {
            // One axis of a contiguous tensor: add whole rows (the common case).
            let (dim, inner) = (ds[a], product(&ds[a + 1..]));
            if inner > 0 {
                for (b, orow) in o.chunks_exact_mut(inner).enumerate() {
                    for k in 0..dim {
                        let s = (b * dim + k) * inner;
                        for (x, &y) in orow.iter_mut().zip(&v[s..s + inner]) {
                            *x = f(*x, y);
                        }
                    }
                }
            }
        } else {
            // i: an element of data; j: its position in the reduced output
            broadcast::for_each([&kept[..]], ds, |i, [j]| o[j] = f(o[j], v[i]))?;
        }
        match self {
            Reduce::Mean => {
                let n = count as f32;
                o.iter_mut().for_each(|x| *x /= n);
            }
            Reduce::L2 => o.iter_mut().for_each(|x| *x = x.sqrt()),
            Reduce::Sum | Reduce::Max => {}
        }
        Ok(())
    }
}
