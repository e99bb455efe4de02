//! Small single-precision matrix products without allocation.
//!
//! The products of a bundle graph are skinny (one side is a channel count, 3 to a few hundred),
//! so two simple kernels cover them: C in 4 × 16 register blocks accumulated as
//! `a[i, p] · B[p, :]` (for C at least 8 wide), and dot products against a transposed copy of B kept on the stack (narrow
//! C, like the final 3-channel layer). Both are compiled twice, plain and with AVX2 + FMA, the
//! latter chosen at run time when the CPU has it. Other layouts, and products of over 2^21
//! multiply-adds (batches of frames), go to `matrixmultiply` (which allocates its packing
//! buffers).

use crate::error::{NativeError, NativeResult};

/// Largest `k · n` for the narrow kernel's on-stack transpose of B.
const NARROW_MAX: usize = 2048;
/// Products of more multiply-adds than this go to `matrixmultiply`.
const LARGE: usize = 1 << 21;
/// From this many columns a product of ≤ 4 rows streams B instead of tiling it.
const STREAM_MIN_N: usize = 512;

/// Rows i0..i0+RR, columns j0..j0+16 of A·B (the 16-wide tile of `rows_body`).
#[inline(always)]
fn tile<const RR: usize>(
    k: usize,
    a: &[f32],
    (rsa, csa): (usize, usize),
    i0: usize,
    b: &[f32],
    rsb: usize,
    j0: usize,
) -> [[f32; 16]; RR] {
    let mut acc = [[0.0f32; 16]; RR];
    for p in 0..k {
        let Some(brow) = b.get(p * rsb + j0..p * rsb + j0 + 16) else {
            break;
        };
        let brow: &[f32; 16] = match brow.try_into() {
            Ok(r) => r,
            Err(_) => break,
        };
        for (r, accr) in acc.iter_mut().enumerate() {
            let x = a[(i0 + r) * rsa + p * csa];
            for j in 0..16 {
                accr[j] += x * brow[j];
            }
        }
    }
    acc
}

/// Wide products of a few rows (one frame through a decoder matrix): B is read once, row
/// by row in memory order, each of its rows added into every C row (C stays in cache).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn stream_rows(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    (rsa, csa): (usize, usize),
    b: &[f32],
    rsb: usize,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    for i in 0..m {
        let crow = &mut c[i * rsc..i * rsc + n];
        if beta == 0.0 {
            crow.fill(0.0);
        } else {
            crow.iter_mut().for_each(|o| *o *= beta);
        }
    }
    for p in 0..k {
        let brow = &b[p * rsb..p * rsb + n];
        for i in 0..m {
            let x = alpha * a[i * rsa + p * csa];
            let crow = &mut c[i * rsc..i * rsc + n];
            for (o, &y) in crow.iter_mut().zip(brow) {
                *o += x * y;
            }
        }
    }
}

/// C rows as sums of B rows, in 4 × 16 register blocks (edges one element at a time).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn rows_body(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    (rsa, csa): (usize, usize),
    b: &[f32],
    rsb: usize,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    const R: usize = 4;
    const W: usize = 16;
    if m <= R && n >= STREAM_MIN_N {
        stream_rows(m, k, n, alpha, a, (rsa, csa), b, rsb, beta, c, rsc);
        return;
    }
    let mut i0 = 0;
    while i0 < m {
        let rows = R.min(m - i0);
        let mut j0 = 0;
        while j0 < n {
            let cols = W.min(n - j0);
            let mut acc = [[0.0f32; W]; R];
            if cols == W {
                // full-width tiles: fixed-size accumulators, one pass over B's rows per tile
                match rows {
                    4 => acc = tile::<4>(k, a, (rsa, csa), i0, b, rsb, j0),
                    3 => acc[..3].copy_from_slice(&tile::<3>(k, a, (rsa, csa), i0, b, rsb, j0)),
                    2 => acc[..2].copy_from_slice(&tile::<2>(k, a, (rsa, csa), i0, b, rsb, j0)),
                    _ => acc[..1].copy_from_slice(&tile::<1>(k, a, (rsa, csa), i0, b, rsb, j0)),
                }
            } else {
                for p in 0..k {
                    let brow = &b[p * rsb + j0..p * rsb + j0 + cols];
                    for (r, accr) in acc.iter_mut().enumerate().take(rows) {
                        let av = a[(i0 + r) * rsa + p * csa];
                        for (x, &y) in accr.iter_mut().zip(brow) {
                            *x += av * y;
                        }
                    }
                }
            }
            for (r, accr) in acc.iter().enumerate().take(rows) {
                let crow = &mut c[(i0 + r) * rsc + j0..(i0 + r) * rsc + j0 + cols];
                if beta == 0.0 {
                    for (o, &v) in crow.iter_mut().zip(accr) {
                        *o = alpha * v;
                    }
                } else {
                    for (o, &v) in crow.iter_mut().zip(accr) {
                        *o = alpha * v + beta * *o;
                    }
                }
            }
            j0 += W;
        }
        i0 += R;
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn narrow_body(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    rsa: usize,
    bt: &[f32],
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    for i in 0..m {
        let arow = &a[i * rsa..i * rsa + k];
        for j in 0..n {
            let bcol = &bt[j * k..(j + 1) * k];
            // eight partial sums, so the loop vectorises
            let mut acc = [0.0f32; 8];
            let mut ca = arow.chunks_exact(8);
            let mut cb = bcol.chunks_exact(8);
            for (x, y) in (&mut ca).zip(&mut cb) {
                for l in 0..8 {
                    acc[l] += x[l] * y[l];
                }
            }
            let mut s = 0.0f32;
            for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
                s += x * y;
            }
            let dot = acc.iter().sum::<f32>() + s;
            let o = &mut c[i * rsc + j];
            *o = alpha * dot + if beta == 0.0 { 0.0 } else { beta * *o };
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn rows_avx2(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    sa: (usize, usize),
    b: &[f32],
    rsb: usize,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    rows_body(m, k, n, alpha, a, sa, b, rsb, beta, c, rsc)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn narrow_avx2(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    rsa: usize,
    bt: &[f32],
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    narrow_body(m, k, n, alpha, a, rsa, bt, beta, c, rsc)
}

pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// One past the last element a `rows × cols` operand with strides `(rs, cs)` addresses
/// (`None` for a negative stride or an overflow).
fn extent(rows: usize, cols: usize, (rs, cs): (isize, isize)) -> Option<usize> {
    if rows == 0 || cols == 0 {
        return Some(0);
    }
    let (rs, cs) = (usize::try_from(rs).ok()?, usize::try_from(cs).ok()?);
    (rows - 1)
        .checked_mul(rs)?
        .checked_add((cols - 1).checked_mul(cs)?)?
        .checked_add(1)
}

/// C (m×n) = alpha · A (m×k) · B (k×n) + beta · C, with non-negative strides. Every slice
/// must hold each element its strides address (checked: an error otherwise, so the
/// pointer-based kernel below never reads or writes out of bounds).
#[allow(clippy::too_many_arguments)]
pub fn sgemm(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    (rsa, csa): (isize, isize),
    b: &[f32],
    (rsb, csb): (isize, isize),
    beta: f32,
    c: &mut [f32],
    (rsc, csc): (isize, isize),
) -> NativeResult<()> {
    let fits = |len: usize, rows, cols, st| extent(rows, cols, st).is_some_and(|e| e <= len);
    if !(fits(a.len(), m, k, (rsa, csa))
        && fits(b.len(), k, n, (rsb, csb))
        && fits(c.len(), m, n, (rsc, csc)))
    {
        return Err(NativeError::shape(format!(
            "matrix product {m}×{k}×{n}: operands of {}, {}, {} values do not match",
            a.len(),
            b.len(),
            c.len()
        )));
    }
    if m == 0 || n == 0 {
        return Ok(());
    }
    let nonneg = [rsa, csa, rsb, csb, rsc, csc].iter().all(|&s| s >= 0);
    // Big products (batches of frames) are faster with matrixmultiply's packed kernels;
    // per-frame ones stay here, allocation-free.
    let big = m.saturating_mul(k).saturating_mul(n) > LARGE;
    if nonneg && csc == 1 && csb == 1 && n >= 8 && !big {
        let (sa, rsb, rsc) = ((rsa as usize, csa as usize), rsb as usize, rsc as usize);
        if has_avx2() {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            unsafe {
                rows_avx2(m, k, n, alpha, a, sa, b, rsb, beta, c, rsc)
            };
            #[cfg(target_arch = "x86_64")]
            return Ok(());
        }
        rows_body(m, k, n, alpha, a, sa, b, rsb, beta, c, rsc);
        return Ok(());
    }
    if nonneg && csc == 1 && csa == 1 && k * n <= NARROW_MAX && !big {
        let mut bt = [0.0f32; NARROW_MAX];
        for p in 0..k {
            for j in 0..n {
                bt[j * k + p] = b[p * rsb as usize + j * csb as usize];
            }
        }
        let (rsa, rsc) = (rsa as usize, rsc as usize);
        if has_avx2() {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            unsafe {
                narrow_avx2(m, k, n, alpha, a, rsa, &bt[..k * n], beta, c, rsc)
            };
            #[cfg(target_arch = "x86_64")]
            return Ok(());
        }
        narrow_body(m, k, n, alpha, a, rsa, &bt[..k * n], beta, c, rsc);
        return Ok(());
    }
    if k == 0 {
        for i in 0..m {
            for j in 0..n {
                let o = &mut c[(i as isize * rsc + j as isize * csc) as usize];
                *o = if beta == 0.0 { 0.0 } else { beta * *o };
            }
        }
        return Ok(());
    }
    // SAFETY: `sgemm` checked that the slices hold every element the strides address.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            alpha,
            a.as_ptr(),
            rsa,
            csa,
            b.as_ptr(),
            rsb,
            csb,
            beta,
            c.as_mut_ptr(),
            rsc,
            csc,
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, k: usize, n: usize, a: &[f32], b: &[f32]) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                for p in 0..k {
                    c[i * n + j] += a[i * k + p] * b[p * n + j];
                }
            }
        }
        c
    }

    #[test]
    fn operands_too_small_for_their_strides_are_errors() {
        let (a, b) = (vec![1.0f32; 6], vec![1.0f32; 6]);
        let mut c = vec![0.0f32; 4];
        assert!(sgemm(2, 3, 2, 1.0, &a, (3, 1), &b, (2, 1), 0.0, &mut c, (2, 1)).is_ok());
        assert!(sgemm(2, 4, 2, 1.0, &a, (4, 1), &b, (2, 1), 0.0, &mut c, (2, 1)).is_err());
        assert!(sgemm(
            2,
            3,
            2,
            1.0,
            &a,
            (3, 1),
            &b,
            (2, 1),
            0.0,
            &mut c[..3],
            (2, 1)
        )
        .is_err());
        assert!(sgemm(2, 3, 2, 1.0, &a, (-3, 1), &b, (2, 1), 0.0, &mut c, (2, 1)).is_err());
    }

    #[test]
    fn every_kernel_matches_the_naive_product() {
        for &(m, k, n) in &[
            (5, 3, 16),
            (7, 16, 3),
            (4, 64, 64),
            (3, 1, 1),
            (9, 70, 40),
            (2, 3, 9),
        ] {
            let a: Vec<f32> = (0..m * k)
                .map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.1)
                .collect();
            let b: Vec<f32> = (0..k * n)
                .map(|i| ((i * 5 % 13) as f32 - 6.0) * 0.1)
                .collect();
            let want = naive(m, k, n, &a, &b);
            let mut c = vec![1.0; m * n];
            sgemm(
                m,
                k,
                n,
                1.0,
                &a,
                (k as isize, 1),
                &b,
                (n as isize, 1),
                0.0,
                &mut c,
                (n as isize, 1),
            )
            .unwrap();
            for (x, y) in c.iter().zip(&want) {
                assert!((x - y).abs() < 1e-4, "{m}×{k}×{n}: {x} vs {y}");
            }
            // transposed B goes to the fallback (or the narrow kernel)
            let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
            let mut c2 = vec![0.5; m * n];
            sgemm(
                m,
                k,
                n,
                2.0,
                &a,
                (k as isize, 1),
                &bt,
                (1, k as isize),
                1.0,
                &mut c2,
                (n as isize, 1),
            )
            .unwrap();
            for (x, y) in c2.iter().zip(&want) {
                assert!((x - (2.0 * y + 0.5)).abs() < 1e-4, "{m}×{k}×{n} transposed");
            }
        }
    }
}
