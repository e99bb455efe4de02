//! Compiling a bundle graph for one direction and one frame count into a plan of steps.
//!
//! 1. Prune: keep only the nodes the wanted output needs.
//! 2. Fold: with the tables fed as constants and the frame tensor's shape known, every node
//!    that does not depend on frame data (shape arithmetic, the one-hot pooling matrix, table
//!    reshapes) is evaluated once, now.
//! 3. Dry run: the remaining nodes run once on zeros, which sizes every buffer.
//! 4. Fuse: a graph convolution written as `ReduceSum(Mul(Gather(X, idx), w))` (the forms of
//!    docs/bundle.md) becomes one sparse product, and a product with a mostly-zero constant
//!    matrix (landmark pooling) a sparse product too; reshapes whose input dies with them move
//!    the buffer instead of copying it.
//!
//! Running a plan then writes into the buffers of the dry run: no allocation.

use std::collections::HashMap;

use super::onnx::{Graph, Node};
use super::ops::{self, OpResult};
use super::tensor::{DType, Data, Tensor};

/// y[o, i, :] = Σ_e vals[e] · x[o, cols[e], :] over the row's entries, for each outer `o`.
#[derive(Debug, Clone)]
pub struct Sparse {
    outer: usize,
    dim_in: usize,
    inner: usize,
    rows: usize,
    row_ptr: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f32>,
}

impl Sparse {
    fn new(outer: usize, dim_in: usize, inner: usize, dense_rows: &[Vec<(usize, f32)>]) -> Self {
        let mut row_ptr = Vec::with_capacity(dense_rows.len() + 1);
        let (mut cols, mut vals) = (Vec::new(), Vec::new());
        row_ptr.push(0);
        for row in dense_rows {
            for &(c, v) in row {
                if v != 0.0 {
                    cols.push(c as u32);
                    vals.push(v);
                }
            }
            row_ptr.push(cols.len());
        }
        Sparse {
            outer,
            dim_in,
            inner,
            rows: dense_rows.len(),
            row_ptr,
            cols,
            vals,
        }
    }

    fn out_len(&self) -> usize {
        self.outer * self.rows * self.inner
    }

    fn run(&self, x: &[f32], y: &mut [f32]) {
        match self.inner {
            1 => self.run_fixed::<1>(x, y),
            2 => self.run_fixed::<2>(x, y),
            3 => self.run_fixed::<3>(x, y),
            4 => self.run_fixed::<4>(x, y),
            _ => self.run_any(x, y),
        }
    }

    fn run_fixed<const K: usize>(&self, x: &[f32], y: &mut [f32]) {
        let (din, rows) = (self.dim_in, self.rows);
        for o in 0..self.outer {
            let xo = &x[o * din * K..(o + 1) * din * K];
            let yo = &mut y[o * rows * K..(o + 1) * rows * K];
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
        let (din, rows, inner) = (self.dim_in, self.rows, self.inner);
        for o in 0..self.outer {
            let xo = &x[o * din * inner..(o + 1) * din * inner];
            let yo = &mut y[o * rows * inner..(o + 1) * rows * inner];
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

#[derive(Debug, Clone)]
enum Kind {
    /// An ONNX node run by [`ops::run`].
    Op(usize),
    /// A fused sparse product.
    Sparse(Sparse),
    /// A reshape whose input is not needed afterwards: the buffer moves to the output.
    Move,
}

#[derive(Debug, Clone)]
struct Step {
    kind: Kind,
    ins: Vec<Option<usize>>,
    out: usize,
    scratch: Vec<Tensor>,
}

/// A compiled plan for one frame count.
#[derive(Debug)]
pub struct Plan {
    pub frames: usize,
    slots: Vec<Tensor>,
    steps: Vec<Step>,
    input: usize,
    output: usize,
    nodes: Vec<Node>,
    pub fused: usize,
    /// `FACERET_NATIVE_PROFILE=1`: time per step, printed when the plan is dropped.
    profile: Option<(Vec<std::time::Duration>, usize)>,
}

impl Drop for Plan {
    fn drop(&mut self) {
        let Some((times, runs)) = &self.profile else {
            return;
        };
        if *runs == 0 {
            return;
        }
        let total: f64 = times.iter().map(|t| t.as_secs_f64()).sum();
        eprintln!(
            "native plan, {} frame(s): {} steps, {:.1} µs per run over {runs} runs",
            self.frames,
            self.steps.len(),
            total * 1e6 / *runs as f64
        );
        let mut order: Vec<usize> = (0..times.len()).collect();
        order.sort_by(|&a, &b| times[b].cmp(&times[a]));
        for &i in order.iter().take(12) {
            let label = match &self.steps[i].kind {
                Kind::Op(n) => {
                    let node = &self.nodes[*n];
                    format!("{} {:?}", node.op, self.slots[self.steps[i].out].shape)
                }
                Kind::Sparse(sp) => format!(
                    "sparse {}×{} ({} nonzeros, outer {}, inner {})",
                    sp.rows,
                    sp.dim_in,
                    sp.vals.len(),
                    sp.outer,
                    sp.inner
                ),
                Kind::Move => "move".into(),
            };
            eprintln!(
                "  {:8.1} µs  {label}",
                times[i].as_secs_f64() * 1e6 / *runs as f64
            );
        }
    }
}

const MOVABLE: [&str; 5] = ["Reshape", "Squeeze", "Unsqueeze", "Flatten", "Identity"];

impl Plan {
    /// Compiles `graph` for `frames` frames of `[frames, v_in, 3]` in `input_name`, producing
    /// `output_name`; `consts` are every other input (tables) and the initializers.
    pub fn compile(
        graph: &Graph,
        consts: &HashMap<String, Tensor>,
        input_name: &str,
        v_in: usize,
        output_name: &str,
        frames: usize,
    ) -> Result<Plan, String> {
        // 1. prune
        let mut producer: HashMap<&str, usize> = HashMap::new();
        for (i, n) in graph.nodes.iter().enumerate() {
            for o in &n.outputs {
                producer.insert(o.as_str(), i);
            }
        }
        let mut needed = vec![false; graph.nodes.len()];
        let mut stack: Vec<&str> = vec![output_name];
        while let Some(name) = stack.pop() {
            if let Some(&i) = producer.get(name) {
                if !needed[i] {
                    needed[i] = true;
                    stack.extend(graph.nodes[i].inputs.iter().map(String::as_str));
                }
            }
        }
        if !producer.contains_key(output_name) {
            return Err(format!("no node produces '{output_name}'"));
        }

        // 2 + 3. fold constants, dry-run the rest
        enum Val {
            Const(usize),
            Dyn(usize),
        }
        let mut slots: Vec<Tensor> = Vec::new();
        let mut vals: HashMap<String, Val> = HashMap::new();
        let mut input = Tensor::default();
        input.f32_mut(&[frames, v_in, 3]);
        slots.push(input);
        vals.insert(input_name.to_string(), Val::Dyn(0));
        let const_slot = |name: &str, slots: &mut Vec<Tensor>, vals: &mut HashMap<String, Val>| {
            if !vals.contains_key(name) {
                if let Some(t) = consts.get(name) {
                    slots.push(t.clone());
                    vals.insert(name.to_string(), Val::Const(slots.len() - 1));
                }
            }
        };
        let mut steps: Vec<Step> = Vec::new();
        let mut nodes: Vec<Node> = Vec::new();
        for (i, node) in graph.nodes.iter().enumerate() {
            if !needed[i] {
                continue;
            }
            let mut ins: Vec<Option<usize>> = Vec::with_capacity(node.inputs.len());
            let mut dynamic = false;
            for name in &node.inputs {
                if name.is_empty() {
                    ins.push(None);
                    continue;
                }
                const_slot(name, &mut slots, &mut vals);
                match vals.get(name) {
                    Some(Val::Const(s)) => ins.push(Some(*s)),
                    Some(Val::Dyn(s)) => {
                        dynamic = true;
                        ins.push(Some(*s));
                    }
                    None => return Err(format!("{}: input '{name}' is not known", node.label())),
                }
            }
            // The shape of a frame tensor is known in this plan: Shape folds.
            if matches!(node.op.as_str(), "Shape" | "Size") {
                dynamic = false;
            }
            let mut outs = vec![Tensor::default(); node.outputs.len().max(1)];
            let mut scratch = Vec::new();
            {
                let refs: Vec<Option<&Tensor>> = ins.iter().map(|s| s.map(|s| &slots[s])).collect();
                ops::run(node, &refs, &mut outs, &mut scratch)
                    .map_err(|e| format!("{}: {e}", node.label()))?;
            }
            if dynamic && node.outputs.len() != 1 {
                return Err(format!(
                    "{}: operators with {} outputs are not supported on frame data",
                    node.label(),
                    node.outputs.len()
                ));
            }
            for (name, t) in node.outputs.iter().zip(outs) {
                slots.push(t);
                let s = slots.len() - 1;
                vals.insert(
                    name.clone(),
                    if dynamic { Val::Dyn(s) } else { Val::Const(s) },
                );
                if dynamic {
                    nodes.push(node.clone());
                    steps.push(Step {
                        kind: Kind::Op(nodes.len() - 1),
                        ins: ins.clone(),
                        out: s,
                        scratch: std::mem::take(&mut scratch),
                    });
                }
            }
        }
        let output = match vals.get(output_name) {
            Some(Val::Const(s)) | Some(Val::Dyn(s)) => *s,
            None => return Err(format!("'{output_name}' was not computed")),
        };
        let mut plan = Plan {
            frames,
            slots,
            steps,
            input: 0,
            output,
            nodes,
            fused: 0,
            profile: None,
        };
        plan.fuse();
        plan.moves();
        plan.release_unused();
        if std::env::var("FACERET_NATIVE_PROFILE").as_deref() == Ok("1") {
            plan.profile = Some((vec![std::time::Duration::ZERO; plan.steps.len()], 0));
        }
        Ok(plan)
    }

    fn producer_step(&self, slot: usize) -> Option<usize> {
        self.steps.iter().position(|s| s.out == slot)
    }

    fn consumers(&self, slot: usize) -> usize {
        let used = self
            .steps
            .iter()
            .map(|s| s.ins.iter().filter(|i| **i == Some(slot)).count())
            .sum::<usize>();
        used + usize::from(slot == self.output)
    }

    fn op_of(&self, step: usize) -> Option<&Node> {
        match self.steps[step].kind {
            Kind::Op(n) => Some(&self.nodes[n]),
            _ => None,
        }
    }

    fn is_const(&self, slot: usize) -> bool {
        slot != self.input && self.producer_step(slot).is_none()
    }

    /// Sparse-product fusion (see the module docs).
    fn fuse(&mut self) {
        let mut removed = vec![false; self.steps.len()];
        for r in 0..self.steps.len() {
            if let Some((chain, sparse, x)) =
                self.match_conv(r).or_else(|| self.match_sparse_matmul(r))
            {
                for c in chain {
                    removed[c] = true;
                }
                let step = &mut self.steps[r];
                step.kind = Kind::Sparse(sparse);
                step.ins = vec![Some(x)];
                step.scratch.clear();
                self.fused += 1;
            }
        }
        let mut k = 0;
        self.steps.retain(|_| {
            k += 1;
            !removed[k - 1]
        });
    }

    /// ReduceSum(Mul(D, W)) with D = Gather(X, I[n, w], axis k) or Reshape(Gather(X, I[n·w],
    /// axis k)) splitting axis k into (n, w), W constant over (n, w), the sum over w.
    fn match_conv(&self, r: usize) -> Option<(Vec<usize>, Sparse, usize)> {
        let red = self.op_of(r)?;
        if red.op != "ReduceSum" || red.int("keepdims", 1) != 0 {
            return None;
        }
        let step = &self.steps[r];
        let axes = match step.ins.get(1).copied().flatten() {
            Some(a) if self.is_const(a) => self.slots[a].ints().ok()?,
            None => red.ints("axes")?.to_vec(),
            _ => return None,
        };
        let m = step.ins[0]?;
        let mul_step = self.producer_step(m)?;
        let mul = self.op_of(mul_step)?;
        if mul.op != "Mul" || self.consumers(m) != 1 {
            return None;
        }
        let (a, b) = (self.steps[mul_step].ins[0]?, self.steps[mul_step].ins[1]?);
        let (d, w) = if self.is_const(b) {
            (a, b)
        } else if self.is_const(a) {
            (b, a)
        } else {
            return None;
        };
        if self.consumers(d) != 1 {
            return None;
        }
        let mut chain = vec![mul_step];
        let mut dstep = self.producer_step(d)?;
        let dshape = self.slots[d].shape.clone();
        let mut g_op = self.op_of(dstep)?;
        if g_op.op == "Reshape" {
            let g = self.steps[dstep].ins[0]?;
            if self.consumers(g) != 1 {
                return None;
            }
            chain.push(dstep);
            dstep = self.producer_step(g)?;
            g_op = self.op_of(dstep)?;
        }
        if g_op.op != "Gather" {
            return None;
        }
        let (x, idx) = (self.steps[dstep].ins[0]?, self.steps[dstep].ins[1]?);
        if !self.is_const(idx) || self.is_const(x) {
            return None;
        }
        chain.push(dstep);
        let xs = &self.slots[x].shape;
        let k = usize::try_from({
            let a = g_op.int("axis", 0);
            if a < 0 {
                a + xs.len() as i64
            } else {
                a
            }
        })
        .ok()?;
        if k >= xs.len() {
            return None;
        }
        // D must be xs[..k] ++ [n, w] ++ xs[k+1..]
        if dshape.len() != xs.len() + 1 || dshape[..k] != xs[..k] || dshape[k + 2..] != xs[k + 1..]
        {
            return None;
        }
        let (n, width) = (dshape[k], dshape[k + 1]);
        let iv = self.slots[idx].as_i64().ok()?;
        if iv.len() != n * width {
            return None;
        }
        let rank = dshape.len() as i64;
        let ax: Vec<usize> = axes
            .iter()
            .map(|&a| (if a < 0 { a + rank } else { a }) as usize)
            .collect();
        if ax != [k + 1] {
            return None;
        }
        // W broadcast to D: only the (n, w) dimensions may differ from 1.
        let ws = &self.slots[w].shape;
        if ws.len() > dshape.len() {
            return None;
        }
        let off = dshape.len() - ws.len();
        let mut wdims = [1usize; 2];
        for (i, &dw) in ws.iter().enumerate() {
            let pos = i + off;
            if pos == k || pos == k + 1 {
                if dw != 1 && dw != dshape[pos] {
                    return None;
                }
                wdims[pos - k] = dw;
            } else if dw != 1 {
                return None;
            }
        }
        let wv = self.slots[w].as_f32().ok()?;
        let dim_in = xs[k] as i64;
        let rows: Vec<Vec<(usize, f32)>> = (0..n)
            .map(|i| {
                (0..width)
                    .map(|s| {
                        let c = iv[i * width + s];
                        let c = if c < 0 { c + dim_in } else { c } as usize;
                        let wi = (if wdims[0] == 1 { 0 } else { i }) * wdims[1]
                            + if wdims[1] == 1 { 0 } else { s };
                        (c, wv[wi])
                    })
                    .collect()
            })
            .collect();
        if rows.iter().flatten().any(|&(c, _)| c >= xs[k]) {
            return None;
        }
        let outer: usize = xs[..k].iter().product();
        let inner: usize = xs[k + 1..].iter().product();
        let sparse = Sparse::new(outer, xs[k], inner, &rows);
        if sparse.out_len() != self.slots[self.steps[r].out].len() {
            return None;
        }
        Some((chain, sparse, x))
    }

    /// MatMul(A, X) with A a constant 2-D matrix that is mostly zeros.
    fn match_sparse_matmul(&self, r: usize) -> Option<(Vec<usize>, Sparse, usize)> {
        let node = self.op_of(r)?;
        if node.op != "MatMul" {
            return None;
        }
        let (a, x) = (self.steps[r].ins[0]?, self.steps[r].ins[1]?);
        if !self.is_const(a) || self.is_const(x) || self.slots[a].rank() != 2 {
            return None;
        }
        let at = &self.slots[a];
        if at.density() > 0.3 || at.dtype() != DType::F32 {
            return None;
        }
        let xs = &self.slots[x].shape;
        let (m, kk) = (at.shape[0], at.shape[1]);
        if xs.len() < 2 || xs[xs.len() - 2] != kk {
            return None;
        }
        let av = at.as_f32().ok()?;
        let rows: Vec<Vec<(usize, f32)>> = (0..m)
            .map(|i| {
                (0..kk)
                    .map(|c| (c, av[i * kk + c]))
                    .filter(|p| p.1 != 0.0)
                    .collect()
            })
            .collect();
        let outer: usize = xs[..xs.len() - 2].iter().product();
        let sparse = Sparse::new(outer, kk, xs[xs.len() - 1], &rows);
        if sparse.out_len() != self.slots[self.steps[r].out].len() {
            return None;
        }
        Some((Vec::new(), sparse, x))
    }

    /// Frees the buffers no step reads or writes any more (folded constants, fused
    /// intermediates), so a plan holds only what it runs on.
    fn release_unused(&mut self) {
        let mut live = vec![false; self.slots.len()];
        live[self.input] = true;
        live[self.output] = true;
        for step in &self.steps {
            live[step.out] = true;
            for s in step.ins.iter().flatten() {
                live[*s] = true;
            }
        }
        for (slot, keep) in self.slots.iter_mut().zip(live) {
            if !keep {
                *slot = Tensor::default();
            }
        }
    }

    /// Reshapes (and transposes that only move dimensions of size 1) whose data input has no
    /// later reader move the buffer.
    fn moves(&mut self) {
        for i in 0..self.steps.len() {
            let Some(node) = self.op_of(i) else { continue };
            let movable = MOVABLE.contains(&node.op.as_str())
                || (node.op == "Transpose"
                    && self.steps[i]
                        .ins
                        .first()
                        .copied()
                        .flatten()
                        .is_some_and(|s| {
                            ops::keeps_layout(&self.slots[s].shape, node.ints("perm"))
                        }));
            if !movable {
                continue;
            }
            let Some(src) = self.steps[i].ins.first().copied().flatten() else {
                continue;
            };
            if self.is_const(src) || src == self.input || src == self.output {
                continue;
            }
            let later = self.steps[i + 1..]
                .iter()
                .any(|s| s.ins.contains(&Some(src)));
            let others = self.steps[i].ins[1..].contains(&Some(src));
            if !later && !others {
                self.steps[i].kind = Kind::Move;
            }
        }
    }

    pub fn steps(&self) -> usize {
        self.steps.len()
    }

    /// Runs the plan on `frames × V × 3` input floats; writes the output floats.
    pub fn run(&mut self, input: &[f32], output: &mut [f32]) -> OpResult {
        let shape = [self.frames, input.len() / (3 * self.frames.max(1)), 3];
        self.slots[self.input]
            .f32_mut(&shape)
            .copy_from_slice(input);
        let profiling = self.profile.is_some();
        for (si, step) in self.steps.iter_mut().enumerate() {
            let started = profiling.then(std::time::Instant::now);
            let mut out = std::mem::take(&mut self.slots[step.out]);
            let result = match &mut step.kind {
                Kind::Op(n) => {
                    let n = *n;
                    let mut refs: [Option<&Tensor>; 16] = [None; 16];
                    if step.ins.len() > refs.len() {
                        return Err("a node with more than 16 inputs".into());
                    }
                    for (r, s) in refs.iter_mut().zip(&step.ins) {
                        *r = s.map(|s| &self.slots[s]);
                    }
                    let outs = std::slice::from_mut(&mut out);
                    ops::run(
                        &self.nodes[n],
                        &refs[..step.ins.len()],
                        outs,
                        &mut step.scratch,
                    )
                }
                Kind::Sparse(sp) => {
                    // The output was sized by the dry run.
                    let x = step.ins[0].ok_or("sparse step without input")?;
                    match &mut out.data {
                        Data::F32(y) if y.len() == sp.out_len() => {
                            sp.run(self.slots[x].as_f32()?, y);
                            Ok(())
                        }
                        _ => Err("a sparse step's output lost its buffer".into()),
                    }
                }
                Kind::Move => {
                    // The output keeps the shape of the dry run; the data moves.
                    let src = step.ins[0].ok_or("move without input")?;
                    std::mem::swap(&mut out.data, &mut self.slots[src].data);
                    Ok(())
                }
            };
            self.slots[step.out] = out;
            result?;
            if let (Some(t), Some((times, _))) = (started, self.profile.as_mut()) {
                times[si] += t.elapsed();
            }
        }
        if let Some((_, runs)) = self.profile.as_mut() {
            *runs += 1;
        }
        let y = self.slots[self.output].as_f32()?;
        if y.len() != output.len() {
            return Err(format!(
                "the output has {} values, expected {}",
                y.len(),
                output.len()
            ));
        }
        output.copy_from_slice(y);
        Ok(())
    }
}
