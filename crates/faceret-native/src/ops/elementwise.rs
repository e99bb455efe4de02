//! Elementwise operators: arithmetic with broadcasting, comparisons, `Where`, activations,
//! `Clip` and `Cast`. Integer arithmetic wraps (as onnxruntime's does) instead of
//! overflowing.

use super::broadcast::{self, broadcast_shape};
use super::OpResult;
use crate::error::NativeError;
use crate::tensor::{with_elem, DType, Data, Dims, Elem, Tensor};

/// Two-operand arithmetic (`Max` and `Min` with two inputs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Max,
    Min,
}

impl Binary {
    pub fn run(self, a: &Tensor, b: &Tensor, out: &mut Tensor) -> OpResult {
        let osh = broadcast_shape(a.shape(), b.shape())?;
        match (a.data(), b.data()) {
            (Data::F32(av), Data::F32(bv)) => {
                let o = out.f32_mut(&osh)?;
                let (x, y, z) = ((&av[..], a.shape()), (&bv[..], b.shape()), (o, &osh[..]));
                match self {
                    Binary::Add => broadcast::binary(x, y, z, |p, q| p + q),
                    Binary::Sub => broadcast::binary(x, y, z, |p, q| p - q),
                    Binary::Mul => broadcast::binary(x, y, z, |p, q| p * q),
                    Binary::Div => broadcast::binary(x, y, z, |p, q| p / q),
                    Binary::Pow => broadcast::binary(x, y, z, f32::powf),
                    Binary::Max => broadcast::binary(x, y, z, f32::max),
                    Binary::Min => broadcast::binary(x, y, z, f32::min),
                }
            }
            (Data::I64(av), Data::I64(bv)) => {
                let o = out.i64_mut(&osh)?;
                let (x, y, z) = ((&av[..], a.shape()), (&bv[..], b.shape()), (o, &osh[..]));
                match self {
                    Binary::Add => broadcast::binary(x, y, z, i64::wrapping_add),
                    Binary::Sub => broadcast::binary(x, y, z, i64::wrapping_sub),
                    Binary::Mul => broadcast::binary(x, y, z, i64::wrapping_mul),
                    Binary::Div => {
                        broadcast::binary(
                            x,
                            y,
                            z,
                            |p, q| {
                                if q == 0 {
                                    0
                                } else {
                                    p.wrapping_div(q)
                                }
                            },
                        )
                    }
                    Binary::Max => broadcast::binary(x, y, z, i64::max),
                    Binary::Min => broadcast::binary(x, y, z, i64::min),
                    Binary::Pow => {
                        Err(NativeError::unsupported("Pow of integers is not supported"))
                    }
                }
            }
            _ => Err(NativeError::unsupported(format!(
                "operand types {:?} and {:?} are not supported together",
                a.dtype(),
                b.dtype()
            ))),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compare {
    Equal,
    Greater,
}

impl Compare {
    pub fn run(self, a: &Tensor, b: &Tensor, out: &mut Tensor) -> OpResult {
        let osh = broadcast_shape(a.shape(), b.shape())?;
        fn go<T: Elem + PartialOrd>(
            a: &Tensor,
            b: &Tensor,
            osh: &[usize],
            out: &mut Tensor,
            f: impl Fn(T, T) -> bool,
        ) -> OpResult {
            let (av, bv) = (a.view::<T>()?, b.view::<T>()?);
            let o = out.bool_mut(osh)?;
            broadcast::binary((av, a.shape()), (bv, b.shape()), (o, osh), f)
        }
        if a.dtype() != b.dtype() {
            return Err(NativeError::operand(format!(
                "comparison of {:?} with {:?}",
                a.dtype(),
                b.dtype()
            )));
        }
        match (self, a.dtype()) {
            (Compare::Equal, _) => {
                with_elem!(a.dtype(), T => go::<T>(a, b, &osh, out, |x, y| x == y))
            }
            (Compare::Greater, DType::F32) => go::<f32>(a, b, &osh, out, |x, y| x > y),
            (Compare::Greater, DType::I64) => go::<i64>(a, b, &osh, out, |x, y| x > y),
            (Compare::Greater, DType::Bool) => Err(NativeError::operand("Greater of booleans")),
        }
    }
}

/// `Where(cond, x, y)`, all three broadcast together.
pub fn where_op(c: &Tensor, a: &Tensor, b: &Tensor, out: &mut Tensor) -> OpResult {
    let osh = broadcast_shape(&broadcast_shape(c.shape(), a.shape())?, b.shape())?;
    let cv = c.as_bool()?;
    if a.dtype() != b.dtype() {
        return Err(NativeError::operand(format!(
            "Where of {:?} and {:?}",
            a.dtype(),
            b.dtype()
        )));
    }
    with_elem!(a.dtype(), T => {
        let (av, bv) = (a.view::<T>()?, b.view::<T>()?);
        let o = out.make::<T>(&osh)?;
        broadcast::for_each([c.shape(), a.shape(), b.shape()], &osh, |k, [ci, ai, bi]| {
            o[k] = if cv[ci] { av[ai] } else { bv[bi] };
        })
    })
}

/// One-operand operators (f32; `Neg` and `Abs` on i64 too).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Unary {
    Neg,
    Abs,
    Sqrt,
    Reciprocal,
    Relu,
    Sigmoid,
    LeakyRelu(f32),
    Elu(f32),
}

impl Unary {
    pub fn run(self, a: &Tensor, out: &mut Tensor) -> OpResult {
        if let Data::I64(v) = a.data() {
            let f: fn(i64) -> i64 = match self {
                Unary::Neg => i64::wrapping_neg,
                Unary::Abs => i64::wrapping_abs,
                _ => {
                    return Err(NativeError::unsupported(format!(
                        "{self:?} of integers is not supported"
                    )))
                }
            };
            let shape = Dims::from_slice(a.shape())?;
            for (o, &x) in out.i64_mut(&shape)?.iter_mut().zip(v) {
                *o = f(x);
            }
            return Ok(());
        }
        match self {
            Unary::Neg => map(a, out, |v| -v),
            Unary::Abs => map(a, out, f32::abs),
            Unary::Sqrt => map(a, out, f32::sqrt),
            Unary::Reciprocal => map(a, out, |v| 1.0 / v),
            Unary::Relu => map(a, out, |v| v.max(0.0)),
            Unary::Sigmoid => map(a, out, |v| 1.0 / (1.0 + fast_exp(-v))),
            Unary::LeakyRelu(alpha) => map(a, out, |v| if v >= 0.0 { v } else { alpha * v }),
            Unary::Elu(alpha) => map(a, out, |v| {
                if v > 0.0 {
                    v
                } else {
                    alpha * (fast_exp(v.min(0.0)) - 1.0)
                }
            }),
        }
    }
}

pub fn clip(a: &Tensor, lo: f32, hi: f32, out: &mut Tensor) -> OpResult {
    map(a, out, |v| v.max(lo).min(hi))
}

/// `out = f(a)` on f32 data, compiled for AVX2 when the CPU has it.
fn map<F: Fn(f32) -> f32>(a: &Tensor, out: &mut Tensor, f: F) -> OpResult {
    let av = a.as_f32()?;
    let shape = Dims::from_slice(a.shape())?;
    let o = out.f32_mut(&shape)?;
    #[cfg(target_arch = "x86_64")]
    if crate::gemm::has_avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        unsafe { map_avx2(av, o, f) };
        return Ok(());
    }
    map_body(av, o, f);
    Ok(())
}

#[inline(always)]
fn map_body<F: Fn(f32) -> f32>(src: &[f32], dst: &mut [f32], f: F) {
    for (o, &v) in dst.iter_mut().zip(src) {
        *o = f(v);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn map_avx2<F: Fn(f32) -> f32>(src: &[f32], dst: &mut [f32], f: F) {
    map_body(src, dst, f)
}

/// e^x in f32, branch-free so loops of it vectorise (Cephes' expf polynomial on
/// x − n·ln 2, then 2^n from the exponent bits); within 2 ulp of `f32::exp` for normal
/// results, 0 below −87.3, +∞ above 88.7.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5 · 2^23: adding it rounds to an integer
    let under = x < -87.336_54;
    let x = x.clamp(-87.336_54, 88.722_83);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    // 2^n without a float-to-int conversion: n + 127 lands in the low mantissa bits of
    // 2^23 + n + 127.
    let biased = (n + (127.0 + 8_388_608.0))
        .to_bits()
        .wrapping_sub(0x4B00_0000);
    let scale = f32::from_bits(biased << 23);
    let e = y * scale;
    if under {
        0.0
    } else {
        e
    }
}

pub fn cast(a: &Tensor, to: DType, out: &mut Tensor) -> OpResult {
    let shape = Dims::from_slice(a.shape())?;
    fn convert<S: Elem, D: Elem>(
        src: &[S],
        out: &mut Tensor,
        shape: &[usize],
        f: impl Fn(S) -> D,
    ) -> OpResult {
        for (o, &x) in out.make::<D>(shape)?.iter_mut().zip(src) {
            *o = f(x);
        }
        Ok(())
    }
    match (a.data(), to) {
        (Data::F32(v), DType::F32) => convert(v, out, &shape, |x| x),
        (Data::I64(v), DType::F32) => convert(v, out, &shape, |x| x as f32),
        (Data::Bool(v), DType::F32) => convert(v, out, &shape, |x| if x { 1.0f32 } else { 0.0 }),
        // float → int truncates toward zero (saturating; NaN → 0)
        (Data::F32(v), DType::I64) => convert(v, out, &shape, |x| x as i64),
        (Data::I64(v), DType::I64) => convert(v, out, &shape, |x| x),
        (Data::Bool(v), DType::I64) => convert(v, out, &shape, i64::from),
        (Data::F32(v), DType::Bool) => convert(v, out, &shape, |x| x != 0.0),
        (Data::I64(v), DType::Bool) => convert(v, out, &shape, |x| x != 0),
        (Data::Bool(v), DType::Bool) => convert(v, out, &shape, |x| x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_close_to_exp() {
        let mut worst = 0.0f32;
        let mut x = -87.0f32;
        while x < 88.0 {
            let (a, b) = (fast_exp(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
            x += 0.0137;
        }
        assert!(worst < 3e-7, "relative error {worst}");
        assert_eq!(fast_exp(-100.0), 0.0);
        assert_eq!(fast_exp(0.0), 1.0);
        assert!(fast_exp(100.0).is_infinite());
    }
}
