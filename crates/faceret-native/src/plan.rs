//! Compiling a typed model for given inputs into a plan of steps.
//!
//! 1. Prune: keep only the nodes the wanted outputs need.
//! 2. Fold: with the tables fed as constants and the shapes of the dynamic inputs (the
//!    frames) known, every node that does not depend on dynamic data (shape arithmetic, the
//!    one-hot pooling matrix, table reshapes) is evaluated once, now.
//! 3. Dry run: the remaining nodes run once on the example inputs, which sizes every buffer.
//! 4. Fuse: a graph convolution written as `ReduceSum(Mul(Gather(X, idx), w))` (the forms of
//!    docs/bundle.md) becomes one sparse product, and a product with a mostly-zero constant
//!    matrix (landmark pooling) a sparse product too; reshapes whose input dies with them move
//!    the buffer instead of copying it.
//!
//! Running a plan then writes into the buffers of the dry run: no allocation, and no
//! operator looked up by name.

use std::collections::HashMap;

use crate::error::{NativeError, NativeResult};
use crate::model::Model;
use crate::operators::MAX_INPUTS;
use crate::ops::{self, Binary, Op, Reduce};
use crate::sparse::Sparse;
use crate::tensor::{DType, Data, Tensor};

#[derive(Debug, Clone)]
enum Kind {
    /// A decoded operator.
    Op(Op),
    /// A fused sparse product.
    Sparse(Sparse),
    /// A reshape whose input is not needed afterwards: the buffer moves to the output.
    Move,
}

#[derive(Debug, Clone)]
struct Step {
    kind: Kind,
    /// The node's label, for messages and the profile.
    label: String,
    ins: Vec<Option<usize>>,
    out: usize,
    scratch: Vec<Tensor>,
}

/// A compiled plan: fixed input shapes, buffers sized by the dry run.
#[derive(Debug)]
pub struct Plan {
    slots: Vec<Tensor>,
    steps: Vec<Step>,
    inputs: Vec<usize>,
    outputs: Vec<usize>,
    fused: usize,
    /// `FACERET_NATIVE_PROFILE=1`: time per step, printed when the plan is dropped.
    profile: Option<(Vec<std::time::Duration>, usize)>,
    /// Who writes and reads each slot, while compiling (so that fusing is linear in the
    /// steps, not quadratic, on any model).
    index: Index,
}

#[derive(Debug, Default)]
struct Index {
    /// The step writing each slot.
    producer: Vec<Option<usize>>,
    /// How many step inputs and plan outputs read each slot.
    uses: Vec<usize>,
    /// The last step reading each slot.
    last_read: Vec<Option<usize>>,
}

impl Drop for Plan {
    fn drop(&mut self) {
        let Some((times, runs)) = &self.profile else {
            return;
        };
        if *runs == 0 || self.steps.is_empty() {
            return;
        }
        let total: f64 = times.iter().map(|t| t.as_secs_f64()).sum();
        let shape = self.inputs.first().map(|&s| self.slots[s].shape().to_vec());
        eprintln!(
            "native plan, input {shape:?}: {} steps, {:.1} µs per run over {runs} runs",
            self.steps.len(),
            total * 1e6 / *runs as f64
        );
        let mut order: Vec<usize> = (0..times.len()).collect();
        order.sort_by(|&a, &b| times[b].cmp(&times[a]));
        for &i in order.iter().take(12) {
            let step = &self.steps[i];
            let label = match &step.kind {
                Kind::Op(_) => format!("{} {:?}", step.label, self.slots[step.out].shape()),
                Kind::Sparse(sp) => format!(
                    "sparse {}×{} ({} nonzeros, outer {}, inner {})",
                    sp.rows,
                    sp.dim_in,
                    sp.nonzeros(),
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

enum Val {
    Const(usize),
    Dyn(usize),
}

impl Plan {
    /// Compiles `model` to compute `outputs` from the dynamic `inputs` (example values: the
    /// dry run runs on them, and a run takes inputs of the same shapes); `consts` are every
    /// other input (tables) and the initializers. The buffers made while compiling may hold
    /// at most `budget` bytes.
    pub fn compile(
        model: &Model,
        consts: &HashMap<String, Tensor>,
        inputs: Vec<(String, Tensor)>,
        outputs: &[&str],
        budget: usize,
    ) -> NativeResult<Plan> {
        // 1. prune
        let mut producer: HashMap<&str, usize> = HashMap::new();
        for (i, n) in model.nodes.iter().enumerate() {
            producer.insert(n.output.as_str(), i);
        }
        let mut needed = vec![false; model.nodes.len()];
        let mut stack: Vec<&str> = outputs.to_vec();
        while let Some(name) = stack.pop() {
            if let Some(&i) = producer.get(name) {
                if !needed[i] {
                    needed[i] = true;
                    stack.extend(model.nodes[i].inputs.iter().map(String::as_str));
                }
            }
        }

        // 2 + 3. fold constants, dry-run the rest
        let mut slots: Vec<Tensor> = Vec::new();
        let mut vals: HashMap<String, Val> = HashMap::new();
        let mut held = 0usize;
        let mut hold = |t: &Tensor| -> NativeResult<()> {
            held = held.saturating_add(t.bytes());
            if held > budget {
                Err(NativeError::limit(format!(
                    "compiling needs more than {} MiB of buffers (a tensor of shape {:?})",
                    budget >> 20,
                    t.shape()
                )))
            } else {
                Ok(())
            }
        };
        let mut input_slots = Vec::new();
        for (name, t) in inputs {
            hold(&t)?;
            slots.push(t);
            input_slots.push(slots.len() - 1);
            vals.insert(name, Val::Dyn(slots.len() - 1));
        }
        let mut steps: Vec<Step> = Vec::new();
        for (node, _) in model.nodes.iter().zip(&needed).filter(|(_, &n)| n) {
            let mut ins: Vec<Option<usize>> = Vec::with_capacity(node.inputs.len());
            let mut dynamic = false;
            for name in &node.inputs {
                if name.is_empty() {
                    ins.push(None);
                    continue;
                }
                if !vals.contains_key(name) {
                    if let Some(t) = consts.get(name) {
                        hold(t)?;
                        slots.push(t.clone());
                        vals.insert(name.clone(), Val::Const(slots.len() - 1));
                    }
                }
                match vals.get(name) {
                    Some(Val::Const(s)) => ins.push(Some(*s)),
                    Some(Val::Dyn(s)) => {
                        dynamic = true;
                        ins.push(Some(*s));
                    }
                    None => {
                        return Err(NativeError::graph(format!("input '{name}' is not known"))
                            .at_node(node.label()))
                    }
                }
            }
            // The shapes of the dynamic inputs are fixed in this plan: Shape folds.
            if matches!(node.op, Op::Shape { .. }) {
                dynamic = false;
            }
            let mut out = Tensor::default();
            let mut scratch = Vec::new();
            {
                let refs: Vec<Option<&Tensor>> = ins.iter().map(|s| s.map(|s| &slots[s])).collect();
                node.op
                    .run(&refs, &mut out, &mut scratch)
                    .map_err(|e| e.at_node(node.label()))?;
            }
            hold(&out)?;
            for t in &scratch {
                hold(t)?;
            }
            slots.push(out);
            let s = slots.len() - 1;
            vals.insert(
                node.output.clone(),
                if dynamic { Val::Dyn(s) } else { Val::Const(s) },
            );
            if dynamic {
                steps.push(Step {
                    kind: Kind::Op(node.op.clone()),
                    label: node.label(),
                    ins,
                    out: s,
                    scratch,
                });
            }
        }
        let mut output_slots = Vec::with_capacity(outputs.len());
        for &name in outputs {
            if !vals.contains_key(name) {
                if let Some(t) = consts.get(name) {
                    slots.push(t.clone());
                    vals.insert(name.to_string(), Val::Const(slots.len() - 1));
                }
            }
            match vals.get(name) {
                Some(Val::Const(s)) | Some(Val::Dyn(s)) => output_slots.push(*s),
                None => {
                    return Err(NativeError::graph(format!(
                        "no node computes the output '{name}'"
                    )))
                }
            }
        }
        let mut plan = Plan {
            slots,
            steps,
            inputs: input_slots,
            outputs: output_slots,
            fused: 0,
            profile: None,
            index: Index::default(),
        };
        plan.reindex();
        plan.fuse();
        plan.reindex();
        plan.moves();
        plan.index = Index::default();
        plan.release_unused();
        if std::env::var("FACERET_NATIVE_PROFILE").as_deref() == Ok("1") {
            plan.profile = Some((vec![std::time::Duration::ZERO; plan.steps.len()], 0));
        }
        Ok(plan)
    }

    fn reindex(&mut self) {
        let n = self.slots.len();
        let mut index = Index {
            producer: vec![None; n],
            uses: vec![0; n],
            last_read: vec![None; n],
        };
        for (i, step) in self.steps.iter().enumerate() {
            index.producer[step.out] = Some(i);
            for &s in step.ins.iter().flatten() {
                index.uses[s] += 1;
                index.last_read[s] = Some(i);
            }
        }
        for &o in &self.outputs {
            index.uses[o] += 1;
        }
        self.index = index;
    }

    fn producer_step(&self, slot: usize) -> Option<usize> {
        self.index.producer.get(slot).copied().flatten()
    }

    fn consumers(&self, slot: usize) -> usize {
        self.index.uses.get(slot).copied().unwrap_or(0)
    }

    fn op_of(&self, step: usize) -> Option<&Op> {
        match &self.steps.get(step)?.kind {
            Kind::Op(op) => Some(op),
            _ => None,
        }
    }

    /// Input `i` of step `step`, when present.
    fn step_input(&self, step: usize, i: usize) -> Option<usize> {
        self.steps.get(step)?.ins.get(i).copied().flatten()
    }

    fn is_const(&self, slot: usize) -> bool {
        !self.inputs.contains(&slot) && self.producer_step(slot).is_none()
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
                for &s in step.ins.iter().flatten() {
                    self.index.uses[s] -= 1;
                }
                self.index.uses[x] += 1;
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
        let Op::Reduce {
            kind: Reduce::Sum,
            axes,
            keepdims: false,
            ..
        } = self.op_of(r)?
        else {
            return None;
        };
        let axes: Vec<i64> = match self.step_input(r, 1) {
            Some(a) if self.is_const(a) => Tensor::as_i64(&self.slots[a]).ok()?.to_vec(),
            None => axes.as_deref()?.to_vec(),
            _ => return None,
        };
        let m = self.step_input(r, 0)?;
        let mul_step = self.producer_step(m)?;
        if !matches!(self.op_of(mul_step)?, Op::Binary(Binary::Mul)) || self.consumers(m) != 1 {
            return None;
        }
        let (a, b) = (self.step_input(mul_step, 0)?, self.step_input(mul_step, 1)?);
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
        let dshape = self.slots[d].shape().to_vec();
        if matches!(self.op_of(dstep)?, Op::Reshape { .. }) {
            let g = self.step_input(dstep, 0)?;
            if self.consumers(g) != 1 {
                return None;
            }
            chain.push(dstep);
            dstep = self.producer_step(g)?;
        }
        let &Op::Gather { axis } = self.op_of(dstep)? else {
            return None;
        };
        let (x, idx) = (self.step_input(dstep, 0)?, self.step_input(dstep, 1)?);
        if !self.is_const(idx) || self.is_const(x) {
            return None;
        }
        chain.push(dstep);
        let xs = self.slots[x].shape();
        let k = ops::norm_axis(axis, xs.len()).ok()?;
        // D must be xs[..k] ++ [n, w] ++ xs[k+1..]
        if dshape.len() != xs.len() + 1 || dshape[..k] != xs[..k] || dshape[k + 2..] != xs[k + 1..]
        {
            return None;
        }
        let (n, width) = (dshape[k], dshape[k + 1]);
        let iv = self.slots[idx].as_i64().ok()?;
        if Some(iv.len()) != n.checked_mul(width) {
            return None;
        }
        let rank = dshape.len() as i64;
        let ax: Vec<i64> = axes
            .iter()
            .map(|&a| if a < 0 { a + rank } else { a })
            .collect();
        if ax != [k as i64 + 1] {
            return None;
        }
        // W broadcast to D: only the (n, w) dimensions may differ from 1.
        let ws = self.slots[w].shape();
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
        let dim_in = xs[k];
        let mut rows: Vec<Vec<(usize, f32)>> = Vec::with_capacity(n);
        for i in 0..n {
            let mut row = Vec::with_capacity(width);
            for s in 0..width {
                let c = iv[i * width + s];
                // Gather checked every index in the dry run; negative ones count from the end
                let c = if c < 0 { c + dim_in as i64 } else { c };
                let wi = (if wdims[0] == 1 { 0 } else { i }) * wdims[1]
                    + if wdims[1] == 1 { 0 } else { s };
                row.push((usize::try_from(c).ok()?, *wv.get(wi)?));
            }
            rows.push(row);
        }
        let outer = xs[..k].iter().product();
        let inner = xs[k + 1..].iter().product();
        let sparse = Sparse::new(outer, dim_in, inner, &rows)?;
        if sparse.out_len()? != self.slots[self.steps[r].out].len() {
            return None;
        }
        Some((chain, sparse, x))
    }

    /// MatMul(A, X) with A a constant 2-D matrix that is mostly zeros.
    fn match_sparse_matmul(&self, r: usize) -> Option<(Vec<usize>, Sparse, usize)> {
        if !matches!(self.op_of(r)?, Op::MatMul) {
            return None;
        }
        let (a, x) = (self.step_input(r, 0)?, self.step_input(r, 1)?);
        let at = &self.slots[a];
        if !self.is_const(a) || self.is_const(x) || at.rank() != 2 {
            return None;
        }
        if at.density() > 0.3 || at.dtype() != DType::F32 {
            return None;
        }
        let xs = self.slots[x].shape();
        let (m, kk) = (at.shape()[0], at.shape()[1]);
        if xs.len() < 2 || xs[xs.len() - 2] != kk {
            return None;
        }
        let av = at.as_f32().ok()?;
        let rows: Vec<Vec<(usize, f32)>> = av
            .chunks_exact(kk.max(1))
            .take(m)
            .map(|row| {
                row.iter()
                    .enumerate()
                    .filter(|p| *p.1 != 0.0)
                    .map(|(c, &v)| (c, v))
                    .collect()
            })
            .collect();
        if rows.len() != m {
            return None;
        }
        let outer = xs[..xs.len() - 2].iter().product();
        let sparse = Sparse::new(outer, kk, xs[xs.len() - 1], &rows)?;
        if sparse.out_len()? != self.slots[self.steps[r].out].len() {
            return None;
        }
        Some((Vec::new(), sparse, x))
    }

    /// Frees the buffers no step reads or writes any more (folded constants, fused
    /// intermediates), so a plan holds only what it runs on.
    fn release_unused(&mut self) {
        let mut live = vec![false; self.slots.len()];
        for &s in self.inputs.iter().chain(&self.outputs) {
            live[s] = true;
        }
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
            let Some(op) = self.op_of(i) else { continue };
            let Some(src) = self.step_input(i, 0) else {
                continue;
            };
            let movable = op.is_view()
                || matches!(op, Op::Transpose { perm }
                    if ops::keeps_layout(self.slots[src].shape(), perm.as_deref()));
            if !movable
                || self.is_const(src)
                || self.inputs.contains(&src)
                || self.outputs.contains(&src)
            {
                continue;
            }
            let later = self.index.last_read[src].is_some_and(|last| last > i);
            let others = self.steps[i].ins.iter().skip(1).any(|&s| s == Some(src));
            if !later && !others {
                self.steps[i].kind = Kind::Move;
            }
        }
    }

    /// The steps a run takes.
    pub fn steps(&self) -> usize {
        self.steps.len()
    }

    /// How many steps are fused sparse products.
    pub fn fused(&self) -> usize {
        self.fused
    }

    /// Output `i` after the last run (or the dry run).
    pub fn output(&self, i: usize) -> Option<&Tensor> {
        self.outputs.get(i).map(|&s| &self.slots[s])
    }

    /// Sets dynamic input `i`, which must have the compiled shape and type.
    pub fn set_input(&mut self, i: usize, t: &Tensor) -> NativeResult<()> {
        let s = *self
            .inputs
            .get(i)
            .ok_or_else(|| NativeError::operand(format!("no input {i}")))?;
        let slot = &mut self.slots[s];
        if slot.shape() != t.shape() || slot.dtype() != t.dtype() {
            return Err(NativeError::shape(format!(
                "input {i} is {:?} {:?}, the plan was compiled for {:?} {:?}",
                t.dtype(),
                t.shape(),
                slot.dtype(),
                slot.shape()
            )));
        }
        slot.assign(t)
    }

    /// One f32 input in, one f32 output out (the engine's per-frame path): copies `input`
    /// into the first input's buffer, runs, copies the first output into `output`.
    pub fn run_f32(&mut self, input: &[f32], output: &mut [f32]) -> NativeResult<()> {
        let s = *self
            .inputs
            .first()
            .ok_or_else(|| NativeError::graph("the plan has no input"))?;
        match &mut self.slots[s].data {
            Data::F32(v) if v.len() == input.len() => v.copy_from_slice(input),
            _ => {
                return Err(NativeError::shape(format!(
                    "{} input values for a plan compiled for {:?}",
                    input.len(),
                    self.slots[s].shape()
                )))
            }
        }
        self.run()?;
        let y = self
            .output(0)
            .ok_or_else(|| NativeError::graph("the plan has no output"))?
            .as_f32()?;
        if y.len() != output.len() {
            return Err(NativeError::shape(format!(
                "the output has {} values, expected {}",
                y.len(),
                output.len()
            )));
        }
        output.copy_from_slice(y);
        Ok(())
    }

    /// Runs every step on the current inputs.
    pub fn run(&mut self) -> NativeResult<()> {
        let profiling = self.profile.is_some();
        for (si, step) in self.steps.iter_mut().enumerate() {
            let started = profiling.then(std::time::Instant::now);
            let mut out = std::mem::take(&mut self.slots[step.out]);
            let result = match &mut step.kind {
                Kind::Op(op) => {
                    let mut refs: [Option<&Tensor>; MAX_INPUTS] = [None; MAX_INPUTS];
                    if step.ins.len() > refs.len() {
                        return Err(NativeError::limit(format!("more than {MAX_INPUTS} inputs"))
                            .at_node(step.label.as_str()));
                    }
                    for (r, s) in refs.iter_mut().zip(&step.ins) {
                        *r = s.map(|s| &self.slots[s]);
                    }
                    op.run(&refs[..step.ins.len()], &mut out, &mut step.scratch)
                }
                Kind::Sparse(sp) => {
                    // The output was sized by the dry run.
                    let x = step.ins.first().copied().flatten();
                    match (x, &mut out.data) {
                        (Some(x), Data::F32(y)) => {
                            self.slots[x].as_f32().and_then(|xv| sp.run(xv, y))
                        }
                        _ => Err(NativeError::internal("a sparse step lost its buffers")),
                    }
                }
                Kind::Move => {
                    // The output keeps the shape of the dry run; the data moves.
                    match step.ins.first().copied().flatten() {
                        Some(src) => {
                            std::mem::swap(&mut out.data, &mut self.slots[src].data);
                            if out.is_consistent() {
                                Ok(())
                            } else {
                                Err(NativeError::internal(
                                    "the data of a reshape changed size since the dry run",
                                ))
                            }
                        }
                        None => Err(NativeError::internal("a move without input")),
                    }
                }
            };
            self.slots[step.out] = out;
            result.map_err(|e| e.at_node(step.label.as_str()))?;
            if let (Some(t), Some((times, _))) = (started, self.profile.as_mut()) {
                times[si] += t.elapsed();
            }
        }
        if let Some((_, runs)) = self.profile.as_mut() {
            *runs += 1;
        }
        Ok(())
    }
}
