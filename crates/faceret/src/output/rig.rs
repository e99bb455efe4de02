//! The target's own rig out: per frame, the weights of B's morph targets that best reproduce
//! the retargeted frame, bounded to [0, 1], optionally smoothed in time.
//!
//! Each frame solves the box-constrained least squares
//!
//! ```text
//! minimise   ‖A w − d‖² + λ' ‖w − w_prev‖²   subject to 0 ≤ w ≤ 1
//! ```
//!
//! where `d` is the frame's offset from B's rest shape, the columns of `A` are B's morph
//! targets and `w_prev` the previous frame's weights. `λ' = λ · tr(AᵀA) / m` makes `--smooth λ`
//! independent of the mesh's size and units: λ = 1 weighs a unit change of every weight like
//! the fit error of an average target at full weight. The normal matrix `AᵀA` is computed once;
//! each frame needs one product `Aᵀd` and a small dense quadratic program (m × m), solved
//! exactly by a primal active-set method ([`solve_box_qp`]) warm-started from the previous
//! frame, which usually needs one or two linear solves. The residual `‖A w − d‖` per vertex is
//! what the fit loses; [`RigFit::residual`] sums it up over the take.
//!
//! Why not a solver crate: `clarabel` 0.11 (an interior-point conic solver, maintained) solves
//! the same box QPs 12× slower at 18 targets (1.06 ms vs 0.09 ms a frame) and 5× slower at 52
//! (6.3 ms vs 1.3 ms; independent random frames without warm starts, a 2-core machine under
//! load) and to about 1e-4 in the weights, where the active set meets the KKT conditions to
//! rounding (tests below).

use nalgebra::{DMatrix, DVector};

use crate::error::{Error, Result};
use crate::mesh::MorphTarget;
use crate::output::stats::ErrorStats;

/// A tiny ridge (relative to the mean diagonal of `AᵀA`) that keeps the free subproblems
/// positive definite when targets are linearly dependent.
const RIDGE: f64 = 1e-9;
/// Active-set iterations per frame before giving up on exactness (never reached in practice:
/// each iteration fixes or frees one weight).
const MAX_ITERATIONS_PER_TARGET: usize = 20;

/// How to solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigOptions {
    /// Temporal smoothing λ (0: every frame on its own).
    pub smooth: f64,
}

impl Default for RigOptions {
    fn default() -> Self {
        RigOptions { smooth: 0.0 }
    }
}

/// The solved weights of a take and what they leave out.
#[derive(Debug, Clone)]
pub struct RigFit {
    /// `frames × targets`, in [0, 1].
    pub weights: Vec<f32>,
    pub target_names: Vec<String>,
    /// `‖A w − d‖` of every vertex of every frame, in B's units.
    pub residual: ErrorStats,
    /// Active-set iterations over the take (a measure of the work done).
    pub iterations: u64,
}

/// Solves frames one by one (streaming: push frames in order).
#[derive(Debug, Clone)]
pub struct RigSolver {
    rest: Vec<[f32; 3]>,
    targets: Vec<Vec<[f32; 3]>>,
    names: Vec<String>,
    /// `AᵀA + λ' I + ridge`.
    hessian: DMatrix<f64>,
    lambda: f64,
    previous: Vec<f64>,
    started: bool,
    fit: RigFit,
    scratch_d: Vec<f64>,
    scratch_g: Vec<f64>,
    scratch_r: Vec<[f64; 3]>,
}

impl RigSolver {
    /// A solver for the rig `rest` + `targets` (offsets in the same space as the frames).
    pub fn new(rest: &[[f32; 3]], targets: &[MorphTarget], options: RigOptions) -> Result<Self> {
        let v = rest.len();
        if targets.is_empty() {
            return Err(Error::invalid(
                "rig fit",
                "the target rig has no morph targets",
            ));
        }
        if let Some(t) = targets.iter().find(|t| t.deltas.len() != v) {
            return Err(Error::invalid(
                "rig fit",
                format!(
                    "morph target '{}' has {} offsets for {v} vertices",
                    t.name,
                    t.deltas.len()
                ),
            ));
        }
        if !(options.smooth.is_finite() && options.smooth >= 0.0) {
            return Err(Error::invalid(
                "rig fit",
                format!("the smoothing must be a number ≥ 0, not {}", options.smooth),
            ));
        }
        let m = targets.len();
        let mut gram = DMatrix::<f64>::zeros(m, m);
        for i in 0..m {
            for j in i..m {
                let dot = dot3(&targets[i].deltas, &targets[j].deltas);
                gram[(i, j)] = dot;
                gram[(j, i)] = dot;
            }
        }
        let mean_diag = (gram.trace() / m as f64).max(f64::MIN_POSITIVE);
        let lambda = options.smooth * mean_diag;
        let mut hessian = gram;
        for i in 0..m {
            hessian[(i, i)] += lambda + RIDGE * mean_diag;
        }
        Ok(RigSolver {
            rest: rest.to_vec(),
            targets: targets.iter().map(|t| t.deltas.clone()).collect(),
            names: targets.iter().map(|t| t.name.clone()).collect(),
            hessian,
            lambda,
            previous: vec![0.0; m],
            started: false,
            fit: RigFit {
                weights: Vec::new(),
                target_names: targets.iter().map(|t| t.name.clone()).collect(),
                residual: ErrorStats::default(),
                iterations: 0,
            },
            scratch_d: Vec::new(),
            scratch_g: vec![0.0; m],
            scratch_r: Vec::new(),
        })
    }

    pub fn target_names(&self) -> &[String] {
        &self.names
    }

    /// Solves the next frame (`frame` is its index, for the statistics) and keeps its weights
    /// for [`RigSolver::finish`].
    pub fn push(&mut self, frame: usize, positions: &[[f32; 3]]) -> Result<()> {
        self.solve(frame, positions)?;
        self.fit
            .weights
            .extend(self.previous.iter().map(|&x| x as f32));
        Ok(())
    }

    /// Solves the next frame without keeping its weights (a live stream, whose memory must
    /// not grow): they are [`RigSolver::last_weights`] until the next frame. The same
    /// arithmetic as [`RigSolver::push`].
    pub fn solve(&mut self, frame: usize, positions: &[[f32; 3]]) -> Result<()> {
        if positions.len() != self.rest.len() {
            return Err(Error::vertex_count(
                "rig fit",
                format!("frame {frame}"),
                positions.len(),
                "the rig",
                self.rest.len(),
            ));
        }
        let m = self.targets.len();
        crate::output::offsets_into(positions, &self.rest, &mut self.scratch_d);
        // g = Aᵀd + λ' w_prev (no temporal term before the first frame).
        let lambda = if self.started { self.lambda } else { 0.0 };
        for (i, t) in self.targets.iter().enumerate() {
            let mut s = 0.0;
            for (d, x) in t.iter().zip(self.scratch_d.chunks_exact(3)) {
                s += f64::from(d[0]) * x[0] + f64::from(d[1]) * x[1] + f64::from(d[2]) * x[2];
            }
            self.scratch_g[i] = s + lambda * self.previous[i];
        }
        let mut hessian_first;
        let h = if self.started || self.lambda == 0.0 {
            &self.hessian
        } else {
            hessian_first = self.hessian.clone();
            for i in 0..m {
                hessian_first[(i, i)] -= self.lambda;
            }
            &hessian_first
        };
        let mut w = self.previous.clone();
        self.fit.iterations += solve_box_qp(h, &self.scratch_g, &mut w) as u64;
        // Residual per vertex: A w − d.
        self.scratch_r.clear();
        self.scratch_r.extend(
            self.scratch_d
                .chunks_exact(3)
                .map(|x| [-x[0], -x[1], -x[2]]),
        );
        for (t, &wi) in self.targets.iter().zip(&w) {
            if wi == 0.0 {
                continue;
            }
            for (r, d) in self.scratch_r.iter_mut().zip(t) {
                r[0] += wi * f64::from(d[0]);
                r[1] += wi * f64::from(d[1]);
                r[2] += wi * f64::from(d[2]);
            }
        }
        for (v, r) in self.scratch_r.iter().enumerate() {
            let e = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
            self.fit.residual.add(frame, v, e as f32);
        }
        self.previous = w;
        self.started = true;
        Ok(())
    }

    /// The weights of the last frame solved (zeros before the first).
    pub fn last_weights(&self) -> &[f64] {
        &self.previous
    }

    /// The fit's residual over the frames solved so far.
    pub fn residual(&self) -> &ErrorStats {
        &self.fit.residual
    }

    /// The weights and residual of every frame pushed.
    pub fn finish(self) -> RigFit {
        self.fit
    }
}

fn dot3(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            f64::from(p[0]) * f64::from(q[0])
                + f64::from(p[1]) * f64::from(q[1])
                + f64::from(p[2]) * f64::from(q[2])
        })
        .sum()
}

/// Where a variable of the box QP is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bound {
    Free,
    Lower,
    Upper,
}

/// Minimises `½ wᵀHw − gᵀw` over `0 ≤ w ≤ 1` for a symmetric positive definite `H`, starting
/// from `w` (clamped into the box first) and leaving the solution in it; returns the number
/// of iterations. Primal active set: solve for the free weights with the others at their
/// bounds, step toward that solution until a weight hits a bound (which then is fixed), and
/// when the free solution is feasible free the bound weight whose gradient most wants to enter
/// the box; optimal when none does (the KKT conditions hold).
pub fn solve_box_qp(h: &DMatrix<f64>, g: &[f64], w: &mut [f64]) -> usize {
    let m = g.len();
    let scale = (0..m).map(|i| h[(i, i)].abs()).fold(0.0, f64::max)
        + g.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let tolerance = 1e-12 * scale.max(f64::MIN_POSITIVE);
    let mut state: Vec<Bound> = w
        .iter_mut()
        .map(|x| {
            if !x.is_finite() || *x <= 0.0 {
                *x = 0.0;
                Bound::Lower
            } else if *x >= 1.0 {
                *x = 1.0;
                Bound::Upper
            } else {
                Bound::Free
            }
        })
        .collect();
    let mut iterations = 0;
    for _ in 0..MAX_ITERATIONS_PER_TARGET * m.max(1) {
        iterations += 1;
        let free: Vec<usize> = (0..m).filter(|&i| state[i] == Bound::Free).collect();
        if !free.is_empty() {
            let target = free_solution(h, g, w, &free);
            let mut step = 1.0;
            let mut blocking = None;
            for (k, &i) in free.iter().enumerate() {
                let (x, y) = (w[i], target[k]);
                let limit = if y < 0.0 {
                    x / (x - y)
                } else if y > 1.0 {
                    (1.0 - x) / (y - x)
                } else {
                    continue;
                };
                if limit < step {
                    step = limit;
                    blocking = Some((i, if y < 0.0 { Bound::Lower } else { Bound::Upper }));
                }
            }
            for (k, &i) in free.iter().enumerate() {
                w[i] += step * (target[k] - w[i]);
            }
            if let Some((i, bound)) = blocking {
                w[i] = if bound == Bound::Lower { 0.0 } else { 1.0 };
                state[i] = bound;
                continue;
            }
        }
        // The free weights are optimal; does a bound weight want to move into the box?
        let mut best: Option<(usize, f64)> = None;
        for i in 0..m {
            let gradient = (0..m).map(|j| h[(i, j)] * w[j]).sum::<f64>() - g[i];
            let pull = match state[i] {
                Bound::Lower => -gradient,
                Bound::Upper => gradient,
                Bound::Free => continue,
            };
            if pull > tolerance && best.is_none_or(|(_, p)| pull > p) {
                best = Some((i, pull));
            }
        }
        match best {
            Some((i, _)) => state[i] = Bound::Free,
            None => break,
        }
    }
    iterations
}

/// The minimiser over the `free` weights with the others fixed: `H_FF y = g_F − H_FB w_B`.
fn free_solution(h: &DMatrix<f64>, g: &[f64], w: &[f64], free: &[usize]) -> Vec<f64> {
    let k = free.len();
    let m = g.len();
    let is_free: Vec<bool> = (0..m).map(|i| free.contains(&i)).collect();
    let sub = DMatrix::<f64>::from_fn(k, k, |a, b| h[(free[a], free[b])]);
    let rhs = DVector::<f64>::from_fn(k, |a, _| {
        let i = free[a];
        g[i] - (0..m)
            .filter(|&j| !is_free[j])
            .map(|j| h[(i, j)] * w[j])
            .sum::<f64>()
    });
    match sub.clone().cholesky() {
        Some(c) => c.solve(&rhs).iter().copied().collect(),
        // Not positive definite (cannot happen with the ridge): a least-squares solve.
        None => sub
            .svd(true, true)
            .solve(&rhs, 1e-12)
            .map(|x| x.iter().copied().collect())
            .unwrap_or_else(|_| free.iter().map(|&i| w[i]).collect()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The KKT conditions of the box QP at `w`.
    fn kkt_violation(h: &DMatrix<f64>, g: &[f64], w: &[f64]) -> f64 {
        let m = g.len();
        let mut worst = 0.0f64;
        for i in 0..m {
            let gradient = (0..m).map(|j| h[(i, j)] * w[j]).sum::<f64>() - g[i];
            let v = if w[i] <= 0.0 {
                (-gradient).max(0.0)
            } else if w[i] >= 1.0 {
                gradient.max(0.0)
            } else {
                gradient.abs()
            };
            worst = worst.max(v);
            assert!((0.0..=1.0).contains(&w[i]), "{w:?}");
        }
        worst
    }

    fn random(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    #[test]
    fn box_qp_meets_the_kkt_conditions_on_correlated_problems() {
        let mut seed = 0x1234_5678_9abc_def1u64;
        for trial in 0..200 {
            let m = 1 + trial % 12;
            let rows = 3 * m + 5;
            // Correlated columns: each a mix of a few shared ones.
            let base = DMatrix::<f64>::from_fn(rows, 3, |_, _| random(&mut seed));
            let a = DMatrix::<f64>::from_fn(rows, m, |r, c| {
                base[(r, c % 3)] + 0.05 * random(&mut seed)
            });
            let d = DVector::<f64>::from_fn(rows, |_, _| 2.0 * random(&mut seed));
            let mut h = a.transpose() * &a;
            for i in 0..m {
                h[(i, i)] += 1e-9;
            }
            let g: Vec<f64> = (a.transpose() * &d).iter().copied().collect();
            let mut w: Vec<f64> = (0..m).map(|_| random(&mut seed)).collect();
            solve_box_qp(&h, &g, &mut w);
            let v = kkt_violation(&h, &g, &w);
            assert!(v < 1e-8 * (1.0 + h.norm()), "trial {trial}: {v} {w:?}");
        }
    }

    fn rig() -> (Vec<[f32; 3]>, Vec<MorphTarget>) {
        let rest: Vec<[f32; 3]> = (0..30).map(|i| [i as f32, (i % 5) as f32, 0.0]).collect();
        let t = |name: &str, f: &dyn Fn(usize) -> [f32; 3]| MorphTarget {
            name: name.into(),
            deltas: (0..30).map(f).collect(),
        };
        let targets = vec![
            t("jawOpen", &|i| [0.0, if i < 15 { -1.0 } else { 0.0 }, 0.1]),
            t("smile", &|i| {
                [if i % 2 == 0 { 0.5 } else { -0.5 }, 0.2, 0.0]
            }),
            t("blink", &|i| [0.0, 0.0, if i > 20 { 0.8 } else { 0.0 }]),
        ];
        (rest, targets)
    }

    #[test]
    fn weights_in_the_box_are_recovered_and_outside_are_clamped() {
        let (rest, targets) = rig();
        let mut s = RigSolver::new(&rest, &targets, RigOptions::default()).unwrap();
        let frames = [[0.3, 0.9, 0.0], [1.4, -0.5, 0.25], [0.0, 0.0, 1.0]];
        for (f, w) in frames.iter().enumerate() {
            let mut p = rest.clone();
            for (t, &wi) in targets.iter().zip(w) {
                for (q, d) in p.iter_mut().zip(&t.deltas) {
                    for k in 0..3 {
                        q[k] += wi * d[k];
                    }
                }
            }
            s.push(f, &p).unwrap();
        }
        let fit = s.finish();
        let w = &fit.weights;
        for (a, b) in w[0..3].iter().zip([0.3, 0.9, 0.0]) {
            assert!((a - b).abs() < 1e-5, "{w:?}");
        }
        // 1.4 and -0.5 are out of the box: clamped, and the residual says so.
        assert!(w[3] == 1.0 && w[4] == 0.0, "{w:?}");
        assert!(fit.residual.worst().0 > 0.1);
        assert_eq!(
            fit.residual.worst().1,
            1,
            "the worst frame is the clamped one"
        );
        assert!((w[8] - 1.0).abs() < 1e-5);
    }

    #[test]
    fn smoothing_pulls_toward_the_previous_frame() {
        let (rest, targets) = rig();
        let run = |smooth: f64| {
            let mut s = RigSolver::new(&rest, &targets, RigOptions { smooth }).unwrap();
            s.push(0, &rest).unwrap();
            let mut p = rest.clone();
            for (q, d) in p.iter_mut().zip(&targets[0].deltas) {
                for k in 0..3 {
                    q[k] += d[k];
                }
            }
            s.push(1, &p).unwrap();
            s.finish().weights[3]
        };
        assert!((run(0.0) - 1.0).abs() < 1e-5);
        let smoothed = run(1.0);
        assert!(smoothed > 0.2 && smoothed < 0.9, "{smoothed}");
        assert!(RigSolver::new(&rest, &targets, RigOptions { smooth: -1.0 }).is_err());
        assert!(RigSolver::new(&rest, &[], RigOptions::default()).is_err());
    }
}
