//! ONNX operators of the native backend (default domain). Every operator writes into output
//! tensors it is handed and resizes them only when their capacity is too small, so a plan that
//! has run once runs again without allocating (`Where` and `Slice` on frame data excepted).

use super::onnx::{Attr, Node};
use super::tensor::{strides, DType, Data, Dims, Tensor, MAX_RANK};

pub type OpResult = Result<(), String>;

/// A short integer list (a shape, axes, starts...) read from a tensor without allocating.
fn int_list(t: &Tensor) -> Result<([i64; MAX_RANK], usize), String> {
    let mut out = [0i64; MAX_RANK];
    let n = t.len();
    if n > MAX_RANK {
        return Err(format!("{n} values where at most {MAX_RANK} are expected"));
    }
    match &t.data {
        Data::I64(v) => out[..n].copy_from_slice(v),
        Data::Bool(v) => {
            for (o, &b) in out.iter_mut().zip(v) {
                *o = i64::from(b);
            }
        }
        Data::F32(_) => return Err("expected an integer tensor".into()),
    }
    Ok((out, n))
}

/// `int_list` of an optional input, else of an attribute.
fn ints_of(
    t: Option<&Tensor>,
    node: &Node,
    attr: &str,
) -> Result<Option<([i64; MAX_RANK], usize)>, String> {
    if let Some(t) = t {
        return int_list(t).map(Some);
    }
    match node.ints(attr) {
        Some(v) if v.len() <= MAX_RANK => {
            let mut out = [0i64; MAX_RANK];
            out[..v.len()].copy_from_slice(v);
            Ok(Some((out, v.len())))
        }
        Some(v) => Err(format!("{} values in '{attr}'", v.len())),
        None => Ok(None),
    }
}

/// Runs `node` on `ins` (absent optional inputs are `None`), writing `outs`.
pub fn run(
    node: &Node,
    ins: &[Option<&Tensor>],
    outs: &mut [Tensor],
    scratch: &mut Vec<Tensor>,
) -> OpResult {
    if !(node.domain.is_empty() || node.domain == "ai.onnx") {
        return Err(format!(
            "operator domain '{}' is not supported",
            node.domain
        ));
    }
    let out = outs.first_mut().ok_or("the node has no output")?;
    let x = |i: usize| -> Result<&Tensor, String> {
        ins.get(i)
            .copied()
            .flatten()
            .ok_or_else(|| format!("input {i} is missing"))
    };
    match node.op.as_str() {
        "Add" => binary_f_or_i(x(0)?, x(1)?, out, |a, b| a + b, |a, b| a + b),
        "Sub" => binary_f_or_i(x(0)?, x(1)?, out, |a, b| a - b, |a, b| a - b),
        "Mul" => binary_f_or_i(x(0)?, x(1)?, out, |a, b| a * b, |a, b| a * b),
        "Div" => binary_f_or_i(
            x(0)?,
            x(1)?,
            out,
            |a, b| a / b,
            |a, b| if b == 0 { 0 } else { a / b },
        ),
        "Pow" => binary_f(x(0)?, x(1)?, out, f32::powf),
        "Max" if ins.len() == 2 => binary_f(x(0)?, x(1)?, out, f32::max),
        "Min" if ins.len() == 2 => binary_f(x(0)?, x(1)?, out, f32::min),
        "Equal" => compare(x(0)?, x(1)?, out, |o| o == std::cmp::Ordering::Equal),
        "Less" => compare(x(0)?, x(1)?, out, |o| o == std::cmp::Ordering::Less),
        "Greater" => compare(x(0)?, x(1)?, out, |o| o == std::cmp::Ordering::Greater),
        "LessOrEqual" => compare(x(0)?, x(1)?, out, |o| o != std::cmp::Ordering::Greater),
        "GreaterOrEqual" => compare(x(0)?, x(1)?, out, |o| o != std::cmp::Ordering::Less),
        "And" => logic(x(0)?, x(1)?, out, |a, b| a && b),
        "Or" => logic(x(0)?, x(1)?, out, |a, b| a || b),
        "Not" => {
            let a = x(0)?;
            let v = a.as_bool()?;
            let shape = Dims::from_slice(&a.shape)?;
            for (o, &b) in out.bool_mut(&shape).iter_mut().zip(v) {
                *o = !b;
            }
            Ok(())
        }
        "Where" => where_op(x(0)?, x(1)?, x(2)?, out),
        "Elu" => {
            let alpha = node.float("alpha", 1.0);
            unary(x(0)?, out, |v| {
                if v > 0.0 {
                    v
                } else {
                    alpha * (fast_exp(v.min(0.0)) - 1.0)
                }
            })
        }
        "Relu" => unary(x(0)?, out, |v| v.max(0.0)),
        "LeakyRelu" => {
            let alpha = node.float("alpha", 0.01);
            unary(x(0)?, out, |v| if v >= 0.0 { v } else { alpha * v })
        }
        "Selu" => {
            let alpha = node.float("alpha", 1.673_263_2);
            let gamma = node.float("gamma", 1.050_701);
            unary(x(0)?, out, |v| {
                gamma
                    * if v > 0.0 {
                        v
                    } else {
                        alpha * (fast_exp(v.min(0.0)) - 1.0)
                    }
            })
        }
        "Sigmoid" => unary(x(0)?, out, |v| 1.0 / (1.0 + fast_exp(-v))),
        "Tanh" => unary(x(0)?, out, f32::tanh),
        "Exp" => unary(x(0)?, out, fast_exp),
        "Log" => unary(x(0)?, out, f32::ln),
        "Sqrt" => unary(x(0)?, out, f32::sqrt),
        "Reciprocal" => unary(x(0)?, out, |v| 1.0 / v),
        "Abs" => unary(x(0)?, out, f32::abs),
        "Floor" => unary(x(0)?, out, f32::floor),
        "Ceil" => unary(x(0)?, out, f32::ceil),
        "Softplus" => unary(x(0)?, out, |v| (1.0 + v.exp()).ln()),
        "Neg" => match &x(0)?.data {
            Data::I64(v) => {
                let s = Dims::from_slice(&x(0)?.shape)?;
                for (o, &a) in out.i64_mut(&s).iter_mut().zip(v) {
                    *o = -a;
                }
                Ok(())
            }
            _ => unary(x(0)?, out, |v| -v),
        },
        "Clip" => {
            let lo = match ins.get(1).copied().flatten() {
                Some(t) => t.as_f32()?.first().copied().unwrap_or(f32::NEG_INFINITY),
                None => node.float("min", f32::NEG_INFINITY),
            };
            let hi = match ins.get(2).copied().flatten() {
                Some(t) => t.as_f32()?.first().copied().unwrap_or(f32::INFINITY),
                None => node.float("max", f32::INFINITY),
            };
            unary(x(0)?, out, |v| v.max(lo).min(hi))
        }
        "Identity" => {
            out.assign(x(0)?);
            Ok(())
        }
        "Cast" => cast(x(0)?, out, node.int("to", 1)),
        "Shape" => {
            let s = &x(0)?.shape;
            let r = s.len() as i64;
            let clamp = |v: i64| (if v < 0 { v + r } else { v }).clamp(0, r) as usize;
            let start = clamp(node.int("start", 0));
            let end = clamp(node.int("end", r)).max(start);
            for (o, &d) in out.i64_mut(&[end - start]).iter_mut().zip(&s[start..end]) {
                *o = d as i64;
            }
            Ok(())
        }
        "Size" => {
            out.i64_mut(&[])[0] = x(0)?.len() as i64;
            Ok(())
        }
        "Reshape" => {
            let data = x(0)?;
            let (spec, n) = int_list(x(1)?)?;
            let shape = reshape_target(&data.shape, &spec[..n], node.int("allowzero", 0) != 0)?;
            copy_reshaped(data, &shape, out)
        }
        "Flatten" => {
            let data = x(0)?;
            let r = data.rank() as i64;
            let mut axis = node.int("axis", 1);
            if axis < 0 {
                axis += r;
            }
            let axis = axis.clamp(0, r) as usize;
            let a: usize = data.shape[..axis].iter().product();
            let b: usize = data.shape[axis..].iter().product();
            copy_reshaped(data, &[a, b], out)
        }
        "Unsqueeze" => {
            let data = x(0)?;
            let (axes, na) = ints_of(ins.get(1).copied().flatten(), node, "axes")?
                .ok_or("Unsqueeze without axes")?;
            let r = data.rank() + na;
            let mut is_new = [false; MAX_RANK];
            for &a in &axes[..na] {
                let a = if a < 0 { a + r as i64 } else { a };
                *is_new
                    .get_mut(usize::try_from(a).map_err(|_| "Unsqueeze: bad axis")?)
                    .ok_or("Unsqueeze: bad axis")? = true;
            }
            let mut shape = Dims::new();
            let mut src = data.shape.iter();
            for new in is_new.iter().take(r) {
                shape.push(if *new {
                    1
                } else {
                    *src.next().ok_or("Unsqueeze: bad axes")?
                })?;
            }
            copy_reshaped(data, &shape, out)
        }
        "Squeeze" => {
            let data = x(0)?;
            let axes = ints_of(ins.get(1).copied().flatten(), node, "axes")?;
            let r = data.rank() as i64;
            let mut shape = Dims::new();
            for (i, &d) in data.shape.iter().enumerate() {
                let drop = match &axes {
                    Some((a, n)) => a[..*n]
                        .iter()
                        .any(|&x| (if x < 0 { x + r } else { x }) as usize == i),
                    None => d == 1,
                };
                if !drop {
                    shape.push(d)?;
                }
            }
            copy_reshaped(data, &shape, out)
        }
        "Concat" => concat(ins, node.int("axis", 0), out),
        "Transpose" => {
            let data = x(0)?;
            let r = data.rank();
            let mut perm = Dims::new();
            match node.ints("perm") {
                Some(p) => {
                    for &v in p {
                        perm.push(usize::try_from(v).map_err(|_| "Transpose: bad perm")?)?;
                    }
                }
                None => {
                    for v in (0..r).rev() {
                        perm.push(v)?;
                    }
                }
            }
            transpose(data, &perm, out)
        }
        "Gather" => gather(x(0)?, x(1)?, node.int("axis", 0), out),
        "Slice" => slice(node, ins, out),
        "Expand" => {
            let data = x(0)?;
            let (t, n) = int_list(x(1)?)?;
            let mut target = Dims::new();
            for &d in &t[..n] {
                target.push(d.max(0) as usize)?;
            }
            let shape = broadcast_shape(&data.shape, &target)?;
            expand(data, &shape, out)
        }
        "Tile" => {
            let data = x(0)?;
            let (reps, n) = int_list(x(1)?)?;
            tile(data, &reps[..n], out)
        }
        "Range" => range(x(0)?, x(1)?, x(2)?, out),
        "ConstantOfShape" => {
            let (t, n) = int_list(x(0)?)?;
            let mut shape = Dims::new();
            for &d in &t[..n] {
                shape.push(d.max(0) as usize)?;
            }
            match node.attr("value") {
                Some(Attr::Tensor(t)) => match &t.data {
                    Data::F32(v) => out.f32_mut(&shape).fill(v.first().copied().unwrap_or(0.0)),
                    Data::I64(v) => out.i64_mut(&shape).fill(v.first().copied().unwrap_or(0)),
                    Data::Bool(v) => out
                        .bool_mut(&shape)
                        .fill(v.first().copied().unwrap_or(false)),
                },
                _ => out.f32_mut(&shape).fill(0.0),
            }
            Ok(())
        }
        "Constant" => {
            let t = match (
                node.attr("value"),
                node.attr("value_float"),
                node.attr("value_floats"),
                node.attr("value_int"),
                node.attr("value_ints"),
            ) {
                (Some(Attr::Tensor(t)), ..) => t.clone(),
                (_, Some(Attr::Float(f)), ..) => Tensor::f32(vec![], vec![*f])?,
                (_, _, Some(Attr::Floats(v)), ..) => Tensor::f32(vec![v.len()], v.clone())?,
                (_, _, _, Some(Attr::Int(i)), _) => Tensor::i64(vec![], vec![*i])?,
                (_, _, _, _, Some(Attr::Ints(v))) => Tensor::i64(vec![v.len()], v.clone())?,
                _ => return Err("Constant without a supported value".into()),
            };
            *out = t;
            Ok(())
        }
        "ReduceSum" | "ReduceMean" | "ReduceMax" | "ReduceMin" | "ReduceProd" => {
            reduce(node, ins, out)
        }
        "MatMul" => matmul(x(0)?, x(1)?, out),
        "Gemm" => gemm(node, x(0)?, x(1)?, ins.get(2).copied().flatten(), out),
        "Einsum" => {
            let eq = match node.attr("equation") {
                Some(Attr::Bytes(b)) => b.as_slice(),
                _ => return Err("Einsum without an equation".into()),
            };
            einsum(eq, x(0)?, x(1)?, ins.len(), out, scratch)
        }
        "BatchNormalization" => batch_norm(node, ins, out),
        op => Err(format!(
            "operator {op} is not supported by the native backend"
        )),
    }
}

// --------------------------------------------------------------------------- broadcasting

/// The numpy broadcast of two shapes.
pub fn broadcast_shape(a: &[usize], b: &[usize]) -> Result<Dims, String> {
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
            return Err(format!("shapes {a:?} and {b:?} do not broadcast"));
        };
    }
    Ok(out)
}

/// Strides of `shape` seen through the broadcast `to` (0 on broadcast dimensions), in a
/// rank-`to.len()` stack array.
fn broadcast_strides(shape: &[usize], to: &[usize]) -> [usize; MAX_RANK] {
    let mut s = [0usize; MAX_RANK];
    let r = to.len();
    let off = r - shape.len();
    let mut acc = 1usize;
    for i in (0..shape.len()).rev() {
        s[i + off] = if shape[i] == 1 { 0 } else { acc };
        acc *= shape[i];
    }
    s
}

/// Calls `f(out_index, a_index, b_index)` for every element of the broadcast.
fn for_each_broadcast(
    ash: &[usize],
    bsh: &[usize],
    osh: &[usize],
    mut f: impl FnMut(usize, usize, usize),
) -> OpResult {
    let r = osh.len();
    if r > MAX_RANK {
        return Err(format!("rank {r} is above {MAX_RANK}"));
    }
    let n: usize = osh.iter().product();
    if n == 0 {
        return Ok(());
    }
    let sa = broadcast_strides(ash, osh);
    let sb = broadcast_strides(bsh, osh);
    if r == 0 {
        f(0, 0, 0);
        return Ok(());
    }
    let inner = osh[r - 1];
    let (ia, ib) = (sa[r - 1], sb[r - 1]);
    let mut idx = [0usize; MAX_RANK];
    let (mut pa, mut pb) = (0usize, 0usize);
    let mut o = 0usize;
    loop {
        for j in 0..inner {
            f(o + j, pa + j * ia, pb + j * ib);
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
            pa += sa[d];
            pb += sb[d];
            if idx[d] < osh[d] {
                break;
            }
            pa -= sa[d] * idx[d];
            pb -= sb[d] * idx[d];
            idx[d] = 0;
        }
    }
}

/// How `b` broadcasts against `a` (when the output has `a`'s shape).
enum Pattern {
    Same,
    Scalar,
    /// `b` repeats every `len` elements (it matches `a`'s trailing dimensions).
    Suffix(usize),
    /// each `b` value covers `inner` consecutive elements (it matches `a`'s leading
    /// dimensions, then 1s).
    Prefix(usize),
    General,
}

fn pattern(a: &[usize], b: &[usize]) -> Pattern {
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

fn binary_typed<T: Copy, U: Copy>(
    a: &[T],
    ash: &[usize],
    b: &[T],
    bsh: &[usize],
    out: &mut [U],
    osh: &[usize],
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
            Pattern::Scalar => {
                let y = b[0];
                for (o, &x) in out.iter_mut().zip(a) {
                    *o = f(x, y);
                }
                return Ok(());
            }
            Pattern::Suffix(len) => {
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
        if let Pattern::Scalar = pattern(bsh, ash) {
            let x = a[0];
            for (o, &y) in out.iter_mut().zip(b) {
                *o = f(x, y);
            }
            return Ok(());
        }
        if let Pattern::Suffix(len) = pattern(bsh, ash) {
            for (oc, bc) in out.chunks_exact_mut(len).zip(b.chunks_exact(len)) {
                for ((o, &y), &x) in oc.iter_mut().zip(bc).zip(a) {
                    *o = f(x, y);
                }
            }
            return Ok(());
        }
    }
    for_each_broadcast(ash, bsh, osh, |o, i, j| out[o] = f(a[i], b[j]))
}

fn binary_f(a: &Tensor, b: &Tensor, out: &mut Tensor, f: impl Fn(f32, f32) -> f32) -> OpResult {
    let osh = broadcast_shape(&a.shape, &b.shape)?;
    let (av, bv) = (a.as_f32()?, b.as_f32()?);
    let o = out.f32_mut(&osh);
    binary_typed(av, &a.shape, bv, &b.shape, o, &osh, f)
}

fn binary_f_or_i(
    a: &Tensor,
    b: &Tensor,
    out: &mut Tensor,
    f: impl Fn(f32, f32) -> f32,
    g: impl Fn(i64, i64) -> i64,
) -> OpResult {
    let osh = broadcast_shape(&a.shape, &b.shape)?;
    match (&a.data, &b.data) {
        (Data::F32(av), Data::F32(bv)) => {
            let o = out.f32_mut(&osh);
            binary_typed(av, &a.shape, bv, &b.shape, o, &osh, f)
        }
        (Data::I64(av), Data::I64(bv)) => {
            let o = out.i64_mut(&osh);
            binary_typed(av, &a.shape, bv, &b.shape, o, &osh, g)
        }
        _ => Err(format!(
            "operand types {:?} and {:?} differ",
            a.dtype(),
            b.dtype()
        )),
    }
}

fn compare(
    a: &Tensor,
    b: &Tensor,
    out: &mut Tensor,
    f: impl Fn(std::cmp::Ordering) -> bool,
) -> OpResult {
    let osh = broadcast_shape(&a.shape, &b.shape)?;
    match (&a.data, &b.data) {
        (Data::F32(av), Data::F32(bv)) => {
            let o = out.bool_mut(&osh);
            binary_typed(av, &a.shape, bv, &b.shape, o, &osh, |x, y| {
                x.partial_cmp(&y).is_some_and(&f)
            })
        }
        (Data::I64(av), Data::I64(bv)) => {
            let o = out.bool_mut(&osh);
            binary_typed(av, &a.shape, bv, &b.shape, o, &osh, |x, y| f(x.cmp(&y)))
        }
        (Data::Bool(av), Data::Bool(bv)) => {
            let o = out.bool_mut(&osh);
            binary_typed(av, &a.shape, bv, &b.shape, o, &osh, |x, y| f(x.cmp(&y)))
        }
        _ => Err("comparison of different types".into()),
    }
}

fn logic(a: &Tensor, b: &Tensor, out: &mut Tensor, f: impl Fn(bool, bool) -> bool) -> OpResult {
    let osh = broadcast_shape(&a.shape, &b.shape)?;
    let (av, bv) = (a.as_bool()?, b.as_bool()?);
    let o = out.bool_mut(&osh);
    binary_typed(av, &a.shape, bv, &b.shape, o, &osh, f)
}

fn where_op(c: &Tensor, a: &Tensor, b: &Tensor, out: &mut Tensor) -> OpResult {
    let osh = broadcast_shape(&broadcast_shape(&c.shape, &a.shape)?, &b.shape)?;
    let cv = c.as_bool()?;
    let cs = broadcast_strides(&c.shape, &osh);
    let n: usize = osh.iter().product();
    let st = strides(&osh);
    let cidx = |o: usize| -> usize {
        let mut rem = o;
        let mut at = 0;
        for d in 0..osh.len() {
            let i = rem / st[d];
            rem %= st[d];
            at += i * cs[d];
        }
        at
    };
    match (&a.data, &b.data) {
        (Data::F32(av), Data::F32(bv)) => {
            let mut tmp = vec![0f32; n];
            for_each_broadcast(&a.shape, &b.shape, &osh, |o, i, j| {
                tmp[o] = if cv[cidx(o)] { av[i] } else { bv[j] }
            })?;
            out.f32_mut(&osh).copy_from_slice(&tmp);
        }
        (Data::I64(av), Data::I64(bv)) => {
            let mut tmp = vec![0i64; n];
            for_each_broadcast(&a.shape, &b.shape, &osh, |o, i, j| {
                tmp[o] = if cv[cidx(o)] { av[i] } else { bv[j] }
            })?;
            out.i64_mut(&osh).copy_from_slice(&tmp);
        }
        _ => return Err("Where: operand types differ".into()),
    }
    Ok(())
}

fn unary<F: Fn(f32) -> f32>(a: &Tensor, out: &mut Tensor, f: F) -> OpResult {
    let av = a.as_f32()?;
    let shape = Dims::from_slice(&a.shape)?;
    let o = out.f32_mut(&shape);
    #[cfg(target_arch = "x86_64")]
    if super::gemm::has_avx2() {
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

fn cast(a: &Tensor, out: &mut Tensor, to: i64) -> OpResult {
    let shape = Dims::from_slice(&a.shape)?;
    match (to, &a.data) {
        (1 | 10 | 11, Data::F32(v)) => out.f32_mut(&shape).copy_from_slice(v),
        (1 | 10 | 11, Data::I64(v)) => {
            for (o, &x) in out.f32_mut(&shape).iter_mut().zip(v) {
                *o = x as f32;
            }
        }
        (1 | 10 | 11, Data::Bool(v)) => {
            for (o, &x) in out.f32_mut(&shape).iter_mut().zip(v) {
                *o = if x { 1.0 } else { 0.0 };
            }
        }
        (6 | 7 | 12 | 13, Data::F32(v)) => {
            for (o, &x) in out.i64_mut(&shape).iter_mut().zip(v) {
                *o = x as i64;
            }
        }
        (6 | 7 | 12 | 13, Data::I64(v)) => out.i64_mut(&shape).copy_from_slice(v),
        (6 | 7 | 12 | 13, Data::Bool(v)) => {
            for (o, &x) in out.i64_mut(&shape).iter_mut().zip(v) {
                *o = i64::from(x);
            }
        }
        (9, Data::F32(v)) => {
            for (o, &x) in out.bool_mut(&shape).iter_mut().zip(v) {
                *o = x != 0.0;
            }
        }
        (9, Data::I64(v)) => {
            for (o, &x) in out.bool_mut(&shape).iter_mut().zip(v) {
                *o = x != 0;
            }
        }
        (9, Data::Bool(v)) => out.bool_mut(&shape).copy_from_slice(v),
        (t, _) => return Err(format!("Cast to element type {t} is not supported")),
    }
    Ok(())
}

// --------------------------------------------------------------------------- shapes

pub fn reshape_target(input: &[usize], spec: &[i64], allowzero: bool) -> Result<Dims, String> {
    let total: usize = input.iter().product();
    let mut shape = Dims::new();
    let mut infer = None;
    for (i, &d) in spec.iter().enumerate() {
        match d {
            -1 => {
                if infer.replace(i).is_some() {
                    return Err("Reshape: more than one -1".into());
                }
                shape.push(1)?;
            }
            0 if !allowzero => {
                shape.push(*input.get(i).ok_or("Reshape: 0 past the input rank")?)?
            }
            d if d < 0 => return Err(format!("Reshape: dimension {d}")),
            d => shape.push(d as usize)?,
        }
    }
    if let Some(i) = infer {
        let known: usize = shape
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, &d)| d)
            .product();
        if known == 0 {
            return Err("Reshape: cannot infer -1 next to a 0 dimension".into());
        }
        shape[i] = total / known;
    }
    if shape.iter().product::<usize>() != total {
        return Err(format!("Reshape: {input:?} cannot become {shape:?}"));
    }
    Ok(shape)
}

fn copy_reshaped(data: &Tensor, shape: &[usize], out: &mut Tensor) -> OpResult {
    if shape.iter().product::<usize>() != data.len() {
        return Err(format!("cannot view {:?} as {shape:?}", data.shape));
    }
    match &data.data {
        Data::F32(v) => out.f32_mut(shape).copy_from_slice(v),
        Data::I64(v) => out.i64_mut(shape).copy_from_slice(v),
        Data::Bool(v) => out.bool_mut(shape).copy_from_slice(v),
    }
    Ok(())
}

fn norm_axis(axis: i64, rank: usize) -> Result<usize, String> {
    let r = rank as i64;
    let a = if axis < 0 { axis + r } else { axis };
    if (0..r.max(1)).contains(&a) {
        Ok(a as usize)
    } else {
        Err(format!("axis {axis} is out of range for rank {rank}"))
    }
}

fn concat(ins: &[Option<&Tensor>], axis: i64, out: &mut Tensor) -> OpResult {
    let first = ins
        .iter()
        .copied()
        .flatten()
        .next()
        .ok_or("Concat of nothing")?;
    let axis = norm_axis(axis, first.rank())?;
    let mut shape = Dims::from_slice(&first.shape)?;
    shape[axis] = ins
        .iter()
        .copied()
        .flatten()
        .map(|p| p.shape.get(axis).copied().unwrap_or(0))
        .sum();
    let outer: usize = shape[..axis].iter().product();
    macro_rules! go {
        ($variant:ident, $mut:ident) => {{
            let o = out.$mut(&shape);
            let mut at = 0;
            for i in 0..outer {
                for p in ins.iter().copied().flatten() {
                    let Data::$variant(v) = &p.data else {
                        return Err("Concat of different types".into());
                    };
                    let chunk: usize = p.shape[axis..].iter().product();
                    o[at..at + chunk].copy_from_slice(&v[i * chunk..(i + 1) * chunk]);
                    at += chunk;
                }
            }
        }};
    }
    match first.dtype() {
        DType::F32 => go!(F32, f32_mut),
        DType::I64 => go!(I64, i64_mut),
        DType::Bool => go!(Bool, bool_mut),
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

fn transpose(data: &Tensor, perm: &[usize], out: &mut Tensor) -> OpResult {
    let r = data.rank();
    if perm.len() != r || r > MAX_RANK {
        return Err(format!("Transpose: perm {perm:?} for rank {r}"));
    }
    let mut p64 = [0i64; MAX_RANK];
    for (d, &p) in p64.iter_mut().zip(perm) {
        *d = p as i64;
    }
    if keeps_layout(&data.shape, Some(&p64[..r])) {
        let mut shape = Dims::new();
        for &p in perm {
            shape.push(*data.shape.get(p).ok_or("Transpose: bad perm")?)?;
        }
        return copy_reshaped(data, &shape, out);
    }
    let mut shape = Dims::new();
    for &p in perm {
        shape.push(*data.shape.get(p).ok_or("Transpose: bad perm")?)?;
    }
    let st = strides(&data.shape);
    let mut src = [0usize; MAX_RANK];
    for (i, &p) in perm.iter().enumerate() {
        src[i] = st[p];
    }
    let n = data.len();
    macro_rules! go {
        ($v:expr, $o:expr) => {{
            let (v, o) = ($v, $o);
            if n > 0 {
                // odometer over the output, innermost dimension in a loop
                let inner = shape[r - 1];
                let is = src[r - 1];
                let mut idx = [0usize; MAX_RANK];
                let mut base = 0usize;
                let mut at = 0usize;
                'outer: loop {
                    for j in 0..inner {
                        o[at + j] = v[base + j * is];
                    }
                    at += inner;
                    let mut d = r - 1;
                    loop {
                        if d == 0 {
                            break 'outer;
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
        }};
    }
    if r == 0 {
        out.assign(data);
        return Ok(());
    }
    match &data.data {
        Data::F32(v) => go!(v, out.f32_mut(&shape)),
        Data::I64(v) => go!(v, out.i64_mut(&shape)),
        Data::Bool(v) => go!(v, out.bool_mut(&shape)),
    }
    Ok(())
}

fn gather(data: &Tensor, indices: &Tensor, axis: i64, out: &mut Tensor) -> OpResult {
    let axis = norm_axis(axis, data.rank())?;
    let idx = indices.as_i64()?;
    let dim = data.shape[axis];
    let outer: usize = data.shape[..axis].iter().product();
    let inner: usize = data.shape[axis + 1..].iter().product();
    let mut shape = Dims::new();
    for &d in data.shape[..axis]
        .iter()
        .chain(&indices.shape)
        .chain(&data.shape[axis + 1..])
    {
        shape.push(d)?;
    }
    for &i in idx {
        if i >= dim as i64 || i < -(dim as i64) {
            return Err(format!("Gather: index {i} is out of range for {dim}"));
        }
    }
    macro_rules! go {
        ($v:expr, $o:expr) => {{
            let (v, o) = ($v, $o);
            match inner {
                1 => gather_rows::<1, _>(v, o, idx, outer, dim),
                2 => gather_rows::<2, _>(v, o, idx, outer, dim),
                3 => gather_rows::<3, _>(v, o, idx, outer, dim),
                4 => gather_rows::<4, _>(v, o, idx, outer, dim),
                _ => {
                    let mut at = 0;
                    for b in 0..outer {
                        for &i in idx {
                            let i = if i < 0 { i + dim as i64 } else { i } as usize;
                            let s = (b * dim + i) * inner;
                            o[at..at + inner].copy_from_slice(&v[s..s + inner]);
                            at += inner;
                        }
                    }
                }
            }
        }};
    }
    match &data.data {
        Data::F32(v) => go!(v, out.f32_mut(&shape)),
        Data::I64(v) => go!(v, out.i64_mut(&shape)),
        Data::Bool(v) => go!(v, out.bool_mut(&shape)),
    }
    Ok(())
}

/// Gather of rows of `K` elements (small: a memcpy per row would dominate).
fn gather_rows<const K: usize, T: Copy>(
    v: &[T],
    o: &mut [T],
    idx: &[i64],
    outer: usize,
    dim: usize,
) {
    let mut at = 0;
    for b in 0..outer {
        for &i in idx {
            let i = if i < 0 { i + dim as i64 } else { i } as usize;
            let s = (b * dim + i) * K;
            let src: &[T; K] = match v[s..s + K].try_into() {
                Ok(r) => r,
                Err(_) => return,
            };
            let dst: &mut [T; K] = match (&mut o[at..at + K]).try_into() {
                Ok(r) => r,
                Err(_) => return,
            };
            *dst = *src;
            at += K;
        }
    }
}

fn slice(node: &Node, ins: &[Option<&Tensor>], out: &mut Tensor) -> OpResult {
    let data = ins.first().copied().flatten().ok_or("Slice without data")?;
    let r = data.rank();
    let get = |i: usize| -> Result<Option<Vec<i64>>, String> {
        ins.get(i).copied().flatten().map(Tensor::ints).transpose()
    };
    let (starts, ends) = match (get(1)?, get(2)?) {
        (Some(s), Some(e)) => (s, e),
        _ => (
            node.ints("starts").ok_or("Slice without starts")?.to_vec(),
            node.ints("ends").ok_or("Slice without ends")?.to_vec(),
        ),
    };
    let axes = get(3)?
        .or_else(|| node.ints("axes").map(<[i64]>::to_vec))
        .unwrap_or_else(|| (0..starts.len() as i64).collect());
    let steps = get(4)?.unwrap_or_else(|| vec![1; starts.len()]);
    let mut begin = vec![0i64; r];
    let mut step = vec![1i64; r];
    let mut shape = data.shape.clone();
    for k in 0..starts.len() {
        let a = norm_axis(axes[k], r)?;
        let d = data.shape[a] as i64;
        let s = steps[k];
        if s == 0 {
            return Err("Slice: step 0".into());
        }
        let clampv = |v: i64, lo: i64, hi: i64| v.clamp(lo, hi);
        let mut st = if starts[k] < 0 {
            starts[k] + d
        } else {
            starts[k]
        };
        let mut en = if ends[k] < 0 { ends[k] + d } else { ends[k] };
        if s > 0 {
            st = clampv(st, 0, d);
            en = clampv(en, 0, d);
        } else {
            st = clampv(st, 0, d - 1);
            en = clampv(en, -1, d - 1);
        }
        let len = if s > 0 {
            ((en - st).max(0) + s - 1) / s
        } else {
            ((st - en).max(0) + (-s) - 1) / (-s)
        };
        begin[a] = st;
        step[a] = s;
        shape[a] = len as usize;
    }
    let st = strides(&data.shape);
    let n: usize = shape.iter().product();
    let ost = strides(&shape);
    let src = |o: usize| -> usize {
        let mut rem = o;
        let mut at = 0i64;
        for d in 0..r {
            let i = (rem / ost[d]) as i64;
            rem %= ost[d];
            at += (begin[d] + i * step[d]) * st[d] as i64;
        }
        at as usize
    };
    match &data.data {
        Data::F32(v) => {
            let o = out.f32_mut(&shape);
            for (k, x) in o.iter_mut().enumerate().take(n) {
                *x = v[src(k)];
            }
        }
        Data::I64(v) => {
            let o = out.i64_mut(&shape);
            for (k, x) in o.iter_mut().enumerate().take(n) {
                *x = v[src(k)];
            }
        }
        Data::Bool(v) => {
            let o = out.bool_mut(&shape);
            for (k, x) in o.iter_mut().enumerate().take(n) {
                *x = v[src(k)];
            }
        }
    }
    Ok(())
}

fn expand(data: &Tensor, shape: &[usize], out: &mut Tensor) -> OpResult {
    let zero = [1usize];
    match &data.data {
        Data::F32(v) => {
            let o = out.f32_mut(shape);
            for_each_broadcast(&data.shape, &zero[..0], shape, |k, i, _| o[k] = v[i])
        }
        Data::I64(v) => {
            let o = out.i64_mut(shape);
            for_each_broadcast(&data.shape, &zero[..0], shape, |k, i, _| o[k] = v[i])
        }
        Data::Bool(v) => {
            let o = out.bool_mut(shape);
            for_each_broadcast(&data.shape, &zero[..0], shape, |k, i, _| o[k] = v[i])
        }
    }
}

fn tile(data: &Tensor, reps: &[i64], out: &mut Tensor) -> OpResult {
    let r = data.rank();
    if reps.len() != r {
        return Err("Tile: repeats do not match the rank".into());
    }
    let mut shape = Dims::new();
    for (&d, &k) in data.shape.iter().zip(reps) {
        shape.push(d * k.max(0) as usize)?;
    }
    let ost = strides(&shape);
    let ist = strides(&data.shape);
    let src = |o: usize| -> usize {
        let mut rem = o;
        let mut at = 0;
        for d in 0..r {
            let i = rem / ost[d];
            rem %= ost[d];
            at += (i % data.shape[d]) * ist[d];
        }
        at
    };
    match &data.data {
        Data::F32(v) => {
            for (k, x) in out.f32_mut(&shape).iter_mut().enumerate() {
                *x = v[src(k)];
            }
        }
        Data::I64(v) => {
            for (k, x) in out.i64_mut(&shape).iter_mut().enumerate() {
                *x = v[src(k)];
            }
        }
        Data::Bool(v) => {
            for (k, x) in out.bool_mut(&shape).iter_mut().enumerate() {
                *x = v[src(k)];
            }
        }
    }
    Ok(())
}

fn range(start: &Tensor, limit: &Tensor, delta: &Tensor, out: &mut Tensor) -> OpResult {
    match (&start.data, &limit.data, &delta.data) {
        (Data::I64(s), Data::I64(l), Data::I64(d)) => {
            let (s, l, d) = (s[0], l[0], d[0]);
            if d == 0 {
                return Err("Range: delta 0".into());
            }
            let n = ((l - s) as f64 / d as f64).ceil().max(0.0) as usize;
            for (i, o) in out.i64_mut(&[n]).iter_mut().enumerate() {
                *o = s + i as i64 * d;
            }
        }
        (Data::F32(s), Data::F32(l), Data::F32(d)) => {
            let (s, l, d) = (s[0], l[0], d[0]);
            if d == 0.0 {
                return Err("Range: delta 0".into());
            }
            let n = ((l - s) / d).ceil().max(0.0) as usize;
            for (i, o) in out.f32_mut(&[n]).iter_mut().enumerate() {
                *o = s + i as f32 * d;
            }
        }
        _ => return Err("Range: operand types".into()),
    }
    Ok(())
}

fn reduce(node: &Node, ins: &[Option<&Tensor>], out: &mut Tensor) -> OpResult {
    let data = ins
        .first()
        .copied()
        .flatten()
        .ok_or("reduction without data")?;
    let axes = ints_of(ins.get(1).copied().flatten(), node, "axes")?;
    let keep = node.int("keepdims", 1) != 0;
    let r = data.rank();
    let mut reduced = [false; MAX_RANK];
    match &axes {
        Some((a, n)) if *n > 0 => {
            for &x in &a[..*n] {
                reduced[norm_axis(x, r)?] = true;
            }
        }
        _ if node.int("noop_with_empty_axes", 0) != 0 => {
            out.assign(data);
            return Ok(());
        }
        _ => reduced[..r].iter_mut().for_each(|v| *v = true),
    }
    let mut shape = Dims::new();
    let mut kept = Dims::new();
    for (d, &red) in reduced.iter().enumerate().take(r) {
        if red {
            if keep {
                shape.push(1)?;
            }
            kept.push(1)?;
        } else {
            shape.push(data.shape[d])?;
            kept.push(data.shape[d])?;
        }
    }
    let v = data.as_f32()?;
    let n_out: usize = kept.iter().product();
    let count = (data.len() / n_out.max(1)).max(1) as f32;
    let (init, f): (f32, fn(f32, f32) -> f32) = match node.op.as_str() {
        "ReduceMax" => (f32::NEG_INFINITY, f32::max),
        "ReduceMin" => (f32::INFINITY, f32::min),
        "ReduceProd" => (1.0, |a, b| a * b),
        _ => (0.0, |a, b| a + b),
    };
    let o = out.f32_mut(&shape);
    o.fill(init);
    // Reducing one middle axis of a contiguous tensor: sum rows (the common case).
    let last_kept = (0..r).rev().find(|&d| !reduced[d]);
    let single = (0..r).filter(|&d| reduced[d]).count() == 1;
    if single {
        let a = (0..r).find(|&d| reduced[d]).unwrap_or(0);
        let outer: usize = data.shape[..a].iter().product();
        let dim = data.shape[a];
        let inner: usize = data.shape[a + 1..].iter().product();
        for b in 0..outer {
            let orow = &mut o[b * inner..(b + 1) * inner];
            for k in 0..dim {
                let s = (b * dim + k) * inner;
                for (x, &y) in orow.iter_mut().zip(&v[s..s + inner]) {
                    *x = f(*x, y);
                }
            }
        }
    } else {
        let _ = last_kept;
        for_each_broadcast(&kept, &[], &data.shape, |i, j, _| {
            // i: input element (data has the full shape), j: its reduced position
            o[j] = f(o[j], v[i]);
        })
        .map_err(|e| format!("reduction: {e}"))?;
    }
    if node.op == "ReduceMean" {
        for x in o.iter_mut() {
            *x /= count;
        }
    }
    Ok(())
}

// --------------------------------------------------------------------------- linear algebra

use super::gemm::sgemm;

fn matmul(a: &Tensor, b: &Tensor, out: &mut Tensor) -> OpResult {
    let (av, bv) = (a.as_f32()?, b.as_f32()?);
    let (a1, b1) = (a.rank() == 1, b.rank() == 1);
    let mut ash = Dims::new();
    if a1 {
        ash.push(1)?;
    }
    for &d in &a.shape {
        ash.push(d)?;
    }
    let mut bsh = Dims::from_slice(&b.shape)?;
    if b1 {
        bsh.push(1)?;
    }
    if ash.len() < 2 || bsh.len() < 2 {
        return Err("MatMul of scalars".into());
    }
    let (m, k) = (ash[ash.len() - 2], ash[ash.len() - 1]);
    let (k2, n) = (bsh[bsh.len() - 2], bsh[bsh.len() - 1]);
    if k != k2 {
        return Err(format!("MatMul: {:?} × {:?}", a.shape, b.shape));
    }
    let batch = broadcast_shape(&ash[..ash.len() - 2], &bsh[..bsh.len() - 2])?;
    let mut shape = batch;
    if !a1 {
        shape.push(m)?;
    }
    if !b1 {
        shape.push(n)?;
    }
    let o = out.f32_mut(&shape);
    let nb: usize = batch.iter().product();
    let b_batch: usize = bsh[..bsh.len() - 2].iter().product();
    let a_batch: usize = ash[..ash.len() - 2].iter().product();
    if b_batch == 1 && a_batch == nb {
        // One product: A's batches stacked as rows.
        sgemm(
            nb * m,
            k,
            n,
            1.0,
            av,
            (k as isize, 1),
            bv,
            (n as isize, 1),
            0.0,
            o,
            (n as isize, 1),
        );
        return Ok(());
    }
    let sa = broadcast_strides(&ash[..ash.len() - 2], &batch);
    let sb = broadcast_strides(&bsh[..bsh.len() - 2], &batch);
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
            (k as isize, 1),
            &bv[pb..pb + k * n],
            (n as isize, 1),
            0.0,
            &mut o[pc..pc + m * n],
            (n as isize, 1),
        );
    }
    Ok(())
}

fn gemm(node: &Node, a: &Tensor, b: &Tensor, c: Option<&Tensor>, out: &mut Tensor) -> OpResult {
    let (av, bv) = (a.as_f32()?, b.as_f32()?);
    if a.rank() != 2 || b.rank() != 2 {
        return Err("Gemm needs 2-D operands".into());
    }
    let ta = node.int("transA", 0) != 0;
    let tb = node.int("transB", 0) != 0;
    let alpha = node.float("alpha", 1.0);
    let beta = node.float("beta", 1.0);
    let (m, k) = if ta {
        (a.shape[1], a.shape[0])
    } else {
        (a.shape[0], a.shape[1])
    };
    let (k2, n) = if tb {
        (b.shape[1], b.shape[0])
    } else {
        (b.shape[0], b.shape[1])
    };
    if k != k2 {
        return Err(format!("Gemm: {:?} × {:?}", a.shape, b.shape));
    }
    let o = out.f32_mut(&[m, n]);
    let mut beta_eff = 0.0;
    if let Some(c) = c {
        let cv = c.as_f32()?;
        if cv.len() == n && c.shape.last() == Some(&n) {
            for row in o.chunks_exact_mut(n) {
                row.copy_from_slice(cv);
            }
        } else if cv.len() == m * n && c.shape == [m, n] {
            o.copy_from_slice(cv);
        } else {
            for_each_broadcast(&[m, n], &c.shape, &[m, n], |i, _, j| o[i] = cv[j])?;
        }
        beta_eff = beta;
    }
    let sa = if ta { (1, m as isize) } else { (k as isize, 1) };
    let sb = if tb { (1, k as isize) } else { (n as isize, 1) };
    sgemm(m, k, n, alpha, av, sa, bv, sb, beta_eff, o, (n as isize, 1));
    Ok(())
}

/// Letters of an Einsum term, on the stack.
fn letters(term: &[u8]) -> Result<Dims, String> {
    let mut d = Dims::new();
    for &c in term {
        d.push(usize::from(c))?;
    }
    Ok(d)
}

/// Two-operand Einsum without ellipsis, as a batched matrix product between transposes.
fn einsum(
    eq: &[u8],
    a: &Tensor,
    b: &Tensor,
    operands: usize,
    out: &mut Tensor,
    scratch: &mut Vec<Tensor>,
) -> OpResult {
    let mut buf = [0u8; 64];
    let mut len = 0;
    for &c in eq.iter().filter(|c| !c.is_ascii_whitespace()) {
        *buf.get_mut(len).ok_or("Einsum: equation too long")? = c;
        len += 1;
    }
    let eq = &buf[..len];
    let arrow = eq
        .windows(2)
        .position(|w| w == b"->")
        .ok_or("Einsum needs '->'")?;
    let (lhs, to) = (&eq[..arrow], &eq[arrow + 2..]);
    let comma = lhs.iter().position(|&c| c == b',');
    let (Some(comma), 2) = (comma, operands) else {
        return Err("Einsum: only two operands are supported".into());
    };
    if eq.contains(&b'.') {
        return Err("Einsum: ellipsis is not supported".into());
    }
    let (ta, tb, to) = (
        letters(&lhs[..comma])?,
        letters(&lhs[comma + 1..])?,
        letters(to)?,
    );
    if ta.len() != a.rank() || tb.len() != b.rank() {
        return Err("Einsum: ranks do not match the equation".into());
    }
    let size = |c: usize| -> usize {
        ta.iter()
            .position(|&x| x == c)
            .map(|i| a.shape[i])
            .or_else(|| tb.iter().position(|&x| x == c).map(|i| b.shape[i]))
            .unwrap_or(1)
    };
    let pick = |from: &Dims, f: &dyn Fn(usize) -> bool| -> Result<Dims, String> {
        let mut d = Dims::new();
        for &c in from.iter() {
            if f(c) {
                d.push(c)?;
            }
        }
        Ok(d)
    };
    let batch = pick(&to, &|c| ta.contains(&c) && tb.contains(&c))?;
    let left = pick(&to, &|c| ta.contains(&c) && !tb.contains(&c))?;
    let right = pick(&to, &|c| tb.contains(&c) && !ta.contains(&c))?;
    let contract = pick(&ta, &|c| tb.contains(&c) && !to.contains(&c))?;
    if ta.iter().any(|c| !tb.contains(c) && !to.contains(c))
        || tb.iter().any(|c| !ta.contains(c) && !to.contains(c))
    {
        return Err("Einsum: a letter summed within one operand".into());
    }
    let perm_of = |term: &Dims, groups: [&Dims; 3]| -> Result<Dims, String> {
        let mut p = Dims::new();
        for g in groups {
            for c in g.iter() {
                p.push(term.iter().position(|x| x == c).unwrap_or(0))?;
            }
        }
        Ok(p)
    };
    while scratch.len() < 3 {
        scratch.push(Tensor::default());
    }
    let (sa, rest) = scratch.split_at_mut(1);
    let (sb, sc) = rest.split_at_mut(1);
    transpose(a, &perm_of(&ta, [&batch, &left, &contract])?, &mut sa[0])?;
    transpose(b, &perm_of(&tb, [&batch, &contract, &right])?, &mut sb[0])?;
    let prod = |g: &Dims| g.iter().map(|&c| size(c)).product::<usize>();
    let (nb, m, k, n) = (prod(&batch), prod(&left), prod(&contract), prod(&right));
    let mut inter = Dims::new();
    for &c in batch.iter().chain(left.iter()).chain(right.iter()) {
        inter.push(size(c))?;
    }
    {
        let (av, bv) = (sa[0].as_f32()?, sb[0].as_f32()?);
        let c = sc[0].f32_mut(&inter);
        for bi in 0..nb {
            sgemm(
                m,
                k,
                n,
                1.0,
                &av[bi * m * k..(bi + 1) * m * k],
                (k as isize, 1),
                &bv[bi * k * n..(bi + 1) * k * n],
                (n as isize, 1),
                0.0,
                &mut c[bi * m * n..(bi + 1) * m * n],
                (n as isize, 1),
            );
        }
    }
    let mut order = Dims::new();
    for &c in batch.iter().chain(left.iter()).chain(right.iter()) {
        order.push(c)?;
    }
    let mut perm = Dims::new();
    for c in to.iter() {
        perm.push(order.iter().position(|x| x == c).unwrap_or(0))?;
    }
    transpose(&sc[0], &perm, out)
}

fn batch_norm(node: &Node, ins: &[Option<&Tensor>], out: &mut Tensor) -> OpResult {
    let get = |i: usize| {
        ins.get(i)
            .copied()
            .flatten()
            .ok_or("BatchNormalization input missing")
    };
    let x = get(0)?;
    let (scale, bias, mean, var) = (
        get(1)?.as_f32()?,
        get(2)?.as_f32()?,
        get(3)?.as_f32()?,
        get(4)?.as_f32()?,
    );
    let eps = node.float("epsilon", 1e-5);
    let c = *x.shape.get(1).ok_or("BatchNormalization needs rank ≥ 2")?;
    let inner: usize = x.shape[2..].iter().product();
    let xv = x.as_f32()?;
    let shape = Dims::from_slice(&x.shape)?;
    let o = out.f32_mut(&shape);
    for (i, (oc, xc)) in o
        .chunks_exact_mut(inner.max(1))
        .zip(xv.chunks_exact(inner.max(1)))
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
