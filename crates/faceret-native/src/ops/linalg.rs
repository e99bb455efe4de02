//! Matrix products and normalisation: `MatMul`, `Gemm`, two-operand `Einsum`,
//! `BatchNormalization` (inference form). Operand shapes are checked before any product, and
//! the products themselves check their slices ([`sgemm`]).

use super::broadcast::{broadcast_shape, broadcast_strides};
use super::shape::transpose;
use super::OpResult;
use crate::error::{NativeError, NativeResult};
use crate::gemm::sgemm;
use crate::tensor::{product, strides, Dims, Tensor, MAX_RANK};

pub fn matmul(a: &Tensor, b: &Tensor, out: &mut Tensor) -> OpResult {
    let (av, bv) = (a.as_f32()?, b.as_f32()?);
    let (a1, b1) = (a.rank() == 1, b.rank() == 1);
    let mut ash = Dims::new();
    if a1 {
        ash.push(1)?;
    }
    for &d in a.shape() {
        ash.push(d)?;
    }
    let mut bsh = Dims::from_slice(b.shape())?;
    if b1 {
        bsh.push(1)?;
    }
    if ash.len() < 2 || bsh.len() < 2 {
        return Err(NativeError::shape("MatMul of scalars"));
    }
    let (m, k) = (ash[ash.len() - 2], ash[ash.len() - 1]);
    let (k2, n) = (bsh[bsh.len() - 2], bsh[bsh.len() - 1]);
    if k != k2 {
        return Err(NativeError::shape(format!(
            "MatMul: {:?} × {:?}",
            a.shape(),
            b.shape()
        )));
    }
    let (abatch, bbatch) = (&ash[..ash.len() - 2], &bsh[..bsh.len() - 2]);
    let batch = broadcast_shape(abatch, bbatch)?;
    let mut shape = batch;
    if !a1 {
        shape.push(m)?;
    }
    if !b1 {
        shape.push(n)?;
    }
    let o = out.f32_mut(&shape)?;
    let nb = product(&batch);
    let (ki, ni) = (k as isize, n as isize);
    if product(bbatch) == 1 && product(abatch) == nb {
        // One product: A's batches stacked as rows.
        return sgemm(nb * m, k, n, 1.0, av, (ki, 1), bv, (ni, 1), 0.0, o, (ni, 1));
    }
    let sa = broadcast_strides(abatch, &batch)?;
    let sb = broadcast_strides(bbatch, &batch)?;
    let bst = strides(&batch);
    for bi in 0..nb {
        let (mut oa, mut ob) = (0usize, 0usize);
        let mut rem = bi;
        for d in 0..batch.len() {
            let i = rem / bst[d];
            rem %= bst[d];
            oa += i * sa[d];
            ob += i * sb[d];
        }
        let (pa, pb, pc) = (oa * m * k, ob * k * n, bi * m * n);
        sgemm(
            m,
            k,
            n,
            1.0,
            &av[pa..pa + m * k],
            (ki, 1),
            &bv[pb..pb + k * n],
            (ni, 1),
            0.0,
            &mut o[pc..pc + m * n],
            (ni, 1),
        )?;
    }
    Ok(())
}

pub fn gemm(
    a: &Tensor,
    b: &Tensor,
    c: Option<&Tensor>,
    (alpha, beta): (f32, f32),
    (ta, tb): (bool, bool),
    out: &mut Tensor,
) -> OpResult {
    let (av, bv) = (a.as_f32()?, b.as_f32()?);
    let (&[a0, a1], &[b0, b1]) = (a.shape(), b.shape()) else {
        return Err(NativeError::shape(format!(
            "Gemm needs 2-D operands, got {:?} and {:?}",
            a.shape(),
            b.shape()
        )));
    };
    let (m, k) = if ta { (a1, a0) } else { (a0, a1) };
    let (k2, n) = if tb { (b1, b0) } else { (b0, b1) };
    if k != k2 {
        return Err(NativeError::shape(format!(
            "Gemm: {:?} × {:?}",
            a.shape(),
            b.shape()
        )));
    }
    let o = out.f32_mut(&[m, n])?;
    let mut beta_eff = 0.0;
    if let Some(c) = c {
        let cv = c.as_f32()?;
        if broadcast_shape(c.shape(), &[m, n]).ok().as_deref() != Some(&[m, n][..]) {
            return Err(NativeError::shape(format!(
                "Gemm: C {:?} for a {m}×{n} product",
                c.shape()
            )));
        }
        if c.shape() == [m, n] {
            o.copy_from_slice(cv);
        } else if n > 0 && cv.len() == n && c.shape().last() == Some(&n) {
            for row in o.chunks_exact_mut(n) {
                row.copy_from_slice(cv);
            }
        } else {
            super::broadcast::for_each([c.shape()], &[m, n], |i, [j]| o[i] = cv[j])?;
        }
        beta_eff = beta;
    }
    let (mi, ki, ni) = (m as isize, k as isize, n as isize);
    let sa = if ta { (1, mi) } else { (ki, 1) };
    let sb = if tb { (1, ki) } else { (ni, 1) };
    sgemm(m, k, n, alpha, av, sa, bv, sb, beta_eff, o, (ni, 1))
}

/// A term's letters, each as its byte.
type Letters = Dims;

/// A two-operand Einsum without ellipsis, parsed at load: a batched matrix product between
/// transposes.
#[derive(Debug, Clone, PartialEq)]
pub struct Einsum {
    a: Letters,
    b: Letters,
    out: Letters,
    /// Letters in both operands and the output, in one only and the output, summed.
    batch: Letters,
    left: Letters,
    right: Letters,
    contract: Letters,
}

fn letters(term: &[u8]) -> NativeResult<Letters> {
    let mut d = Dims::new();
    for &c in term {
        if !c.is_ascii_alphabetic() {
            return Err(NativeError::attribute(format!(
                "Einsum: '{}' in a term",
                c as char
            )));
        }
        if d.contains(&usize::from(c)) {
            return Err(NativeError::unsupported(format!(
                "Einsum: letter '{}' twice in one term is not supported",
                c as char
            )));
        }
        d.push(usize::from(c))
            .map_err(|_| NativeError::limit("Einsum: a term of rank above 8"))?;
    }
    Ok(d)
}

fn pick(from: &Letters, f: impl Fn(usize) -> bool) -> Letters {
    let mut d = Dims::new();
    for &c in from.iter() {
        if f(c) {
            // `from` has at most MAX_RANK letters
            let _ = d.push(c);
        }
    }
    d
}

/// Positions in `term` of the letters of `groups`, in order.
fn perm_of(term: &Letters, groups: [&Letters; 3]) -> NativeResult<Dims> {
    let mut p = Dims::new();
    for g in groups {
        for c in g.iter() {
            p.push(
                term.iter()
                    .position(|x| x == c)
                    .ok_or_else(|| NativeError::internal("Einsum: internal letter"))?,
            )?;
        }
    }
    Ok(p)
}

impl Einsum {
    pub fn parse(equation: &[u8]) -> NativeResult<Einsum> {
        let eq: Vec<u8> = equation
            .iter()
            .copied()
            .filter(|c| !c.is_ascii_whitespace())
            .collect();
        let text = String::from_utf8_lossy(&eq).into_owned();
        let arrow = eq.windows(2).position(|w| w == b"->").ok_or_else(|| {
            NativeError::unsupported(format!(
                "Einsum '{text}': no '->' (implicit output is not supported)"
            ))
        })?;
        let (lhs, to) = (&eq[..arrow], &eq[arrow + 2..]);
        let terms: Vec<&[u8]> = lhs.split(|&c| c == b',').collect();
        let [ta, tb] = terms[..] else {
            return Err(NativeError::unsupported(format!(
                "Einsum '{text}': {} operands, only two are supported",
                terms.len()
            )));
        };
        if eq.contains(&b'.') {
            return Err(NativeError::unsupported(format!(
                "Einsum '{text}': ellipsis is not supported"
            )));
        }
        let (a, b, out) = (letters(ta)?, letters(tb)?, letters(to)?);
        if let Some(&c) = out.iter().find(|c| !a.contains(c) && !b.contains(c)) {
            return Err(NativeError::attribute(format!(
                "Einsum '{text}': output letter '{}' is in no operand",
                c as u8 as char
            )));
        }
        if a.iter().any(|c| !b.contains(c) && !out.contains(c))
            || b.iter().any(|c| !a.contains(c) && !out.contains(c))
        {
            return Err(NativeError::unsupported(format!(
                "Einsum '{text}': a letter summed within one operand is not supported"
            )));
        }
        Ok(Einsum {
            batch: pick(&out, |c| a.contains(&c) && b.contains(&c)),
            left: pick(&out, |c| a.contains(&c) && !b.contains(&c)),
            right: pick(&out, |c| b.contains(&c) && !a.contains(&c)),
            contract: pick(&a, |c| b.contains(&c) && !out.contains(&c)),
            a,
            b,
            out,
        })
    }

    pub fn run(
        &self,
        a: &Tensor,
        b: &Tensor,
        out: &mut Tensor,
        scratch: &mut Vec<Tensor>,
    ) -> OpResult {
        if self.a.len() != a.rank() || self.b.len() != b.rank() {
            return Err(NativeError::shape(format!(
                "Einsum: operands of rank {} and {} for terms of {} and {} letters",
                a.rank(),
                b.rank(),
                self.a.len(),
                self.b.len()
            )));
        }
        // every letter's size, the same in both operands
        let mut sizes = [(0usize, 0usize); 2 * MAX_RANK];
        let mut n_sizes = 0;
        for (term, t) in [(&self.a, a), (&self.b, b)] {
            for (&c, &d) in term.iter().zip(t.shape()) {
                match sizes[..n_sizes].iter().find(|(l, _)| *l == c) {
                    Some(&(_, e)) if e != d => {
                        return Err(NativeError::shape(format!(
                            "Einsum: letter '{}' has sizes {e} and {d}",
                            c as u8 as char
                        )))
                    }
                    Some(_) => {}
                    None => {
                        sizes[n_sizes] = (c, d);
                        n_sizes += 1;
                    }
                }
            }
        }
        let size = |c: usize| {
            sizes[..n_sizes]
                .iter()
                .find(|(l, _)| *l == c)
                .map_or(1, |&(_, d)| d)
        };
        let prod = |g: &Letters| g.iter().fold(1usize, |p, &c| p.saturating_mul(size(c)));
        while scratch.len() < 3 {
            scratch.push(Tensor::default());
        }
        let (sa, rest) = scratch.split_at_mut(1);
        let (sb, sc) = rest.split_at_mut(1);
        let (batch, left, right, contract) = (&self.batch, &self.left, &self.right, &self.contract);
        transpose(a, &perm_of(&self.a, [batch, left, contract])?, &mut sa[0])?;
        transpose(b, &perm_of(&self.b, [batch, contract, right])?, &mut sb[0])?;
        let (nb, m, k, n) = (prod(batch), prod(left), prod(contract), prod(right));
        let mut inter = Dims::new();
        for &c in batch.iter().chain(left.iter()).chain(right.iter()) {
            inter.push(size(c))?;
        }
        {
            let (av, bv) = (sa[0].as_f32()?, sb[0].as_f32()?);
            let c = sc[0].f32_mut(&inter)?;
            let (ki, ni) = (k as isize, n as isize);
            for bi in 0..nb {
                sgemm(
                    m,
                    k,
                    n,
                    1.0,
                    &av[bi * m * k..(bi + 1) * m * k],
                    (ki, 1),
                    &bv[bi * k * n..(bi + 1) * k * n],
                    (ni, 1),
                    0.0,
                    &mut c[bi * m * n..(bi + 1) * m * n],
                    (ni, 1),
                )?;
            }
        }
        let mut order = Dims::new();
        for &c in batch.iter().chain(left.iter()).chain(right.iter()) {
            order.push(c)?;
        }
        let mut perm = Dims::new();
        for c in self.out.iter() {
            perm.push(
                order
                    .iter()
                    .position(|x| x == c)
                    .ok_or_else(|| NativeError::internal("Einsum: internal letter"))?,
            )?;
        }
        transpose(&sc[0], &perm, out)
    }
}

/// Inference-mode batch normalisation over axis 1 with `[scale, bias, mean, var]`.
pub fn batch_norm(x: &Tensor, params: [&Tensor; 4], eps: f32, out: &mut Tensor) -> OpResult {
    let c = *x
        .shape()
        .get(1)
        .ok_or_else(|| NativeError::shape("BatchNormalization needs rank ≥ 2"))?;
    let [scale, bias, mean, var] = params.map(Tensor::as_f32);
    let (scale, bias, mean, var) = (scale?, bias?, mean?, var?);
    if [scale.len(), bias.len(), mean.len(), var.len()] != [c; 4] {
        return Err(NativeError::shape(format!(
            "BatchNormalization: parameters of {}, {}, {}, {} values for {c} channels",
            scale.len(),
            bias.len(),
            mean.len(),
            var.len()
        )));
    }
    let inner = product(&x.shape()[2..]);
    let xv = x.as_f32()?;
    let shape = Dims::from_slice(x.shape())?;
    let o = out.f32_mut(&shape)?;
    if inner == 0 {
        return Ok(());
    }
    for (i, (oc, xc)) in o
        .chunks_exact_mut(inner)
        .zip(xv.chunks_exact(inner))
        .enumerate()
    {
        let ch = i % c;
        let s = scale[ch] / (var[ch] + eps).sqrt();
        let t = bias[ch] - mean[ch] * s;
        for (a, &b) in oc.iter_mut().zip(xc) {
            *a = b * s + t;
        }
    }
    Ok(())
}
