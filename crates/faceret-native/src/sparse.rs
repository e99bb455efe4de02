//! The fused sparse product of the native backend: a graph convolution over a neighbour
//! table, or a product with a mostly-zero constant matrix (landmark pooling), as one
//! compressed-row product.

use crate::error::{NativeError, NativeResult};

/// y[o, i, :] = Σ_e vals[e] · x[o, cols[e], :] over the row's entries, for each outer `o`.
/// Every column is below `dim_in` (checked when it is built), and [`Sparse::run`] checks
/// the lengths of `x` and `y`, so it never indexes out of bounds.
#[derive(Debug, Clone)]
pub struct Sparse {
    pub outer: usize,
    pub dim_in: usize,
    pub inner: usize,
    pub rows: usize,
    row_ptr: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f32>,
}

impl Sparse {
    /// From the rows' `(column, value)` entries (zeros dropped); `None` when a column is
    /// not below `dim_in` or a size overflows.
    pub fn new(
        outer: usize,
        dim_in: usize,
        inner: usize,
        dense_rows: &[Vec<(usize, f32)>],
    ) -> Option<Sparse> {
        let mut row_ptr = Vec::with_capacity(dense_rows.len() + 1);
        let (mut cols, mut vals) = (Vec::new(), Vec::new());
        row_ptr.push(0);
        for row in dense_rows {
            for &(c, v) in row {
                if c >= dim_in {
                    return None;
                }
                if v != 0.0 {
                    cols.push(u32::try_from(c).ok()?);
                    vals.push(v);
                }
            }
            row_ptr.push(cols.len());
        }
        let sp = Sparse {
            outer,
            dim_in,
            inner,
            rows: dense_rows.len(),
            row_ptr,
            cols,
            vals,
        };
        sp.in_len()?;
        sp.out_len()?;
        Some(sp)
    }

    pub fn in_len(&self) -> Option<usize> {
        self.outer.checked_mul(self.dim_in)?.checked_mul(self.inner)
    }

    pub fn out_len(&self) -> Option<usize> {
        self.outer.checked_mul(self.rows)?.checked_mul(self.inner)
    }

    pub fn nonzeros(&self) -> usize {
        self.vals.len()
    }

    pub fn run(&self, x: &[f32], y: &mut [f32]) -> NativeResult<()> {
        if Some(x.len()) != self.in_len() || Some(y.len()) != self.out_len() {
            return Err(NativeError::internal(format!(
                "sparse product of {} rows × {} columns × {}: {} values in, {} out",
                self.rows,
                self.dim_in,
                self.inner,
                x.len(),
                y.len()
            )));
        }
        if y.is_empty() {
            return Ok(());
        }
        if x.is_empty() {
            // no columns: every row sums nothing
            y.fill(0.0);
            return Ok(());
        }
        match self.inner {
            1 => self.run_fixed::<1>(x, y),
            2 => self.run_fixed::<2>(x, y),
            3 => self.run_fixed::<3>(x, y),
            4 => self.run_fixed::<4>(x, y),
            _ => self.run_any(x, y),
        }
        Ok(())
    }

    fn run_fixed<const K: usize>(&self, x: &[f32], y: &mut [f32]) {
        for (xo, yo) in x
            .chunks_exact(self.dim_in * K)
            .zip(y.chunks_exact_mut(self.rows * K))
        {
            for (yr, span) in yo.chunks_exact_mut(K).zip(self.row_ptr.windows(2)) {
                let (cs, vs) = (&self.cols[span[0]..span[1]], &self.vals[span[0]..span[1]]);
                let mut acc = [0.0f32; K];
                for (&c, &w) in cs.iter().zip(vs) {
                    let at = c as usize * K;
                    if let Some(xr) = xo.get(at..at + K) {
                        for k in 0..K {
                            acc[k] += w * xr[k];
                        }
                    }
                }
                yr.copy_from_slice(&acc);
            }
        }
    }

    fn run_any(&self, x: &[f32], y: &mut [f32]) {
        let inner = self.inner;
        for (xo, yo) in x
            .chunks_exact(self.dim_in * inner)
            .zip(y.chunks_exact_mut(self.rows * inner))
        {
            for (yr, span) in yo.chunks_exact_mut(inner).zip(self.row_ptr.windows(2)) {
                yr.fill(0.0);
                let (cs, vs) = (&self.cols[span[0]..span[1]], &self.vals[span[0]..span[1]]);
                for (&c, &w) in cs.iter().zip(vs) {
                    let at = c as usize * inner;
                    for (a, &b) in yr.iter_mut().zip(&xo[at..at + inner]) {
                        *a += w * b;
                    }
                }
            }
        }
    }
}
