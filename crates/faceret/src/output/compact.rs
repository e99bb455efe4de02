//! The compact form: a take as a few principal-component morph targets whose weights lie in
//! [0, 1], plus one always-on offset target, computed in passes over the frames so that the
//! memory does not grow with the take (only the `frames × components` weights do).
//!
//! # The basis
//!
//! The frames' offsets from the rest shape, `D` (frames × 3·vertices), are approximated by
//! rank `k` with a randomized range finder (Halko, Martinsson & Tropp 2011): `Y = D Ω` for a
//! Gaussian `Ω` with `k + 10` columns (one pass), one power iteration (`Z = Dᵀ Q`, `Y = D Z`:
//! two passes), then `Bᵀ = Dᵀ Q` (one pass) whose singular vectors give the `k` components `C`
//! (orthonormal rows). A pass keeps one frame at a time; the sketches are `frames × (k + 10)`
//! and `3·vertices × (k + 10)` numbers. Weights are the exact projections `c = C d` (one pass).
//!
//! # Weights in [0, 1]
//!
//! Clients do not all play weights outside [0, 1]: Blender's glTF importer keeps shape-key
//! sliders in 0..1 (widening the range from the first key only), so signed component weights
//! play wrong there. Each component is shifted and scaled to its range over the take:
//! `w = (c − min) / (max − min)`, target `T = C · (max − min)`, and the shifts `Σ min · C` are
//! folded into an extra target ([`OFFSET_TARGET`], first) whose weight is 1 in every key. The
//! shape is unchanged: `rest + offset + Σ w T = rest + Σ c C`.
//!
//! # Normals
//!
//! Clients sum normal offsets linearly (`n = normalize(n₀ + Σ wᵢ Nᵢ)`), but the normals of
//! `rest + Σ c C` are not linear in `c`. The normal offsets are fitted by least squares to the
//! true smooth normals of the compact shape at representative poses of the take (up to 64
//! evenly spaced frames and, per component, the frames of its smallest and largest weight);
//! [`Compact::normal_error`] measures the angle between the linear normals and the true ones
//! over every frame.
//!
//! # Error
//!
//! A last pass evaluates the file as a client does (`f32`, rest + weighted targets) and
//! compares it with every frame: [`Compact::error`].

use nalgebra::{DMatrix, SymmetricEigen};

use crate::error::{Error, Result};
use crate::io::gltf_write::vertex_normals;
use crate::mesh::{Mesh, MorphTarget};
use crate::output::stats::{AngleStats, ErrorStats};
use crate::output::FrameSource;

/// The name of the always-on target holding the components' shifts.
pub const OFFSET_TARGET: &str = "faceret_offset";
/// Extra sketch columns of the randomized range finder.
const OVERSAMPLE: usize = 10;
/// Power iterations (two passes each).
const POWER_ITERATIONS: usize = 1;
/// Evenly spaced poses used to fit the normal offsets (plus two per component).
const NORMAL_POSES: usize = 64;

/// The compact form of a take.
#[derive(Debug, Clone)]
pub struct Compact {
    /// [`OFFSET_TARGET`], then `pc0 .. pc{k-1}`.
    pub targets: Vec<MorphTarget>,
    /// The `NORMAL` offsets of each target.
    pub normal_offsets: Vec<Vec<[f32; 3]>>,
    /// `frames × targets.len()`: 1 for the offset target, then the components' weights in [0, 1].
    pub weights: Vec<f32>,
    /// The distance of every vertex of every frame from the retargeted frame.
    pub error: ErrorStats,
    /// Angles between the linearly blended normals and the compact shape's true normals.
    pub normal_error: AngleStats,
    /// Passes made over the frames.
    pub passes: usize,
}

impl Compact {
    /// The components kept (targets less the offset).
    pub fn components(&self) -> usize {
        self.targets.len() - 1
    }

    /// The mesh to write: `rest` with the compact targets.
    pub fn mesh(&self, rest: &Mesh) -> Mesh {
        Mesh {
            positions: rest.positions.clone(),
            triangles: rest.triangles.clone(),
            parts: rest.parts.clone(),
            morph_targets: self.targets.clone(),
        }
    }
}

/// Compacts the frames of `source` (of the mesh `rest`) to at most `components` components.
pub fn compact(source: &mut dyn FrameSource, rest: &Mesh, components: usize) -> Result<Compact> {
    check_input(source, rest, components)?;
    let n = source.frame_count();
    let rest_pos = rest.positions.clone();
    let mut d = Vec::with_capacity(3 * rest.vertex_count());
    let mut passes = 0usize;
    let q = range_finder(source, &rest_pos, components, &mut d, &mut passes)?;
    // Bᵀ = Dᵀ Q; the right singular vectors of B from B Bᵀ = ZᵀZ.
    let bt = transpose_product(source, &rest_pos, &q, &mut d, "compact: basis")?;
    passes += 1;
    let basis = leading_directions(&bt, components);
    let coords = project(source, &rest_pos, &basis, &mut d)?;
    passes += 1;
    let (targets, weights) = unit_box_targets(&basis, coords, n, 3 * rest.vertex_count());
    let mesh = Mesh {
        positions: rest_pos.clone(),
        triangles: rest.triangles.clone(),
        parts: Vec::new(),
        morph_targets: targets,
    };
    let rest_normals = vertex_normals(&mesh.positions, &mesh.triangles);
    let normal_offsets = fit_normal_offsets(&mesh, &weights, n, &rest_normals);
    let (error, normal_error) =
        played_error(source, &mesh, &weights, &normal_offsets, &rest_normals)?;
    passes += 1;
    Ok(Compact {
        targets: mesh.morph_targets,
        normal_offsets,
        weights,
        error,
        normal_error,
        passes,
    })
}

/// Frames, vertices and components there must be, with the mesh's vertex count.
fn check_input(source: &dyn FrameSource, rest: &Mesh, components: usize) -> Result<()> {
    let v = rest.vertex_count();
    if source.frame_count() == 0 || v == 0 {
        return Err(Error::invalid("compact", "no frames to compact"));
    }
    if source.vertex_count() != v {
        return Err(Error::vertex_count(
            "compact",
            "each frame",
            source.vertex_count(),
            "the mesh",
            v,
        ));
    }
    if components == 0 {
        return Err(Error::invalid(
            "compact",
            "at least one component is needed",
        ));
    }
    Ok(())
}

/// An orthonormal basis `Q` (frames × sketch) of the range of `D`: `Y = D Ω`, then
/// [`POWER_ITERATIONS`] rounds of `Z = Dᵀ Q`, `Y = D Z`. Counts its passes into `passes`.
fn range_finder(
    source: &mut dyn FrameSource,
    rest: &[[f32; 3]],
    components: usize,
    d: &mut Vec<f64>,
    passes: &mut usize,
) -> Result<DMatrix<f64>> {
    let (n, cols) = (source.frame_count(), 3 * rest.len());
    let sketch = (components + OVERSAMPLE).min(n).min(cols);
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let omega: Vec<f32> = (0..cols * sketch).map(|_| gaussian(&mut rng)).collect();
    let mut y = DMatrix::<f64>::zeros(n, sketch);
    source.pass("compact: sketch", &mut |f, frame| {
        crate::output::offsets_into(frame, rest, d);
        for (c, &x) in d.iter().enumerate() {
            if x != 0.0 {
                let row = &omega[c * sketch..(c + 1) * sketch];
                for (j, &o) in row.iter().enumerate() {
                    y[(f, j)] += x * f64::from(o);
                }
            }
        }
        Ok(())
    })?;
    *passes += 1;
    let mut q = y.qr().q();
    for _ in 0..POWER_ITERATIONS {
        let z = transpose_product(source, rest, &q, d, "compact: power iteration")?;
        let z = z.qr().q();
        *passes += 1;
        let y = product(source, rest, &z, d, "compact: power iteration")?;
        *passes += 1;
        q = y.qr().q();
    }
    Ok(q)
}

/// `D Z` (frames × columns of Z) in one pass.
fn product(
    source: &mut dyn FrameSource,
    rest: &[[f32; 3]],
    z: &DMatrix<f64>,
    d: &mut Vec<f64>,
    what: &str,
) -> Result<DMatrix<f64>> {
    let mut y = DMatrix::<f64>::zeros(source.frame_count(), z.ncols());
    source.pass(what, &mut |f, frame| {
        crate::output::offsets_into(frame, rest, d);
        for j in 0..z.ncols() {
            y[(f, j)] = z.column(j).iter().zip(d.iter()).map(|(a, b)| a * b).sum();
        }
        Ok(())
    })?;
    Ok(y)
}

/// `c = C d` for every frame (frames × components, frame-major) in one pass.
fn project(
    source: &mut dyn FrameSource,
    rest: &[[f32; 3]],
    basis: &[Vec<f64>],
    d: &mut Vec<f64>,
) -> Result<Vec<f64>> {
    let k = basis.len();
    let mut coords = vec![0.0f64; source.frame_count() * k];
    source.pass("compact: weights", &mut |f, frame| {
        crate::output::offsets_into(frame, rest, d);
        for (i, c) in basis.iter().enumerate() {
            coords[f * k + i] = c.iter().zip(d.iter()).map(|(a, b)| a * b).sum();
        }
        Ok(())
    })?;
    Ok(coords)
}

/// Each component shifted and scaled into [0, 1] over the take's `n` frames (see the module
/// docs): the targets ([`OFFSET_TARGET`] holding the shifts, then `pc{i}`; `cols` numbers
/// each) and their `n × targets` weights. Takes `coords` to free them before the normals fit.
fn unit_box_targets(
    basis: &[Vec<f64>],
    coords: Vec<f64>,
    n: usize,
    cols: usize,
) -> (Vec<MorphTarget>, Vec<f32>) {
    let k = basis.len();
    let mut offset = vec![0.0f64; cols];
    let mut targets = vec![MorphTarget {
        name: OFFSET_TARGET.into(),
        deltas: Vec::new(),
    }];
    let mut ranges = Vec::with_capacity(k);
    for (i, c) in basis.iter().enumerate() {
        let (lo, hi) = (0..n).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), f| {
            (lo.min(coords[f * k + i]), hi.max(coords[f * k + i]))
        });
        let range = if hi - lo > 0.0 { hi - lo } else { 1.0 };
        for (o, x) in offset.iter_mut().zip(c) {
            *o += lo * x;
        }
        targets.push(MorphTarget {
            name: format!("pc{i}"),
            deltas: to_vec3(c.iter().map(|x| x * range)),
        });
        ranges.push((lo, range));
    }
    targets[0].deltas = to_vec3(offset.iter().copied());
    let mut weights = Vec::with_capacity(n * targets.len());
    for f in 0..n {
        weights.push(1.0f32);
        for (i, &(lo, range)) in ranges.iter().enumerate() {
            weights.push(((coords[f * k + i] - lo) / range).clamp(0.0, 1.0) as f32);
        }
    }
    (targets, weights)
}

/// The file as a client plays it (`f32` blend, linearly blended normals) against every frame,
/// in one pass: position and normal errors.
fn played_error(
    source: &mut dyn FrameSource,
    mesh: &Mesh,
    weights: &[f32],
    normal_offsets: &[Vec<[f32; 3]>],
    rest_normals: &[[f32; 3]],
) -> Result<(ErrorStats, AngleStats)> {
    let (v, t) = (mesh.vertex_count(), mesh.morph_targets.len());
    let mut error = ErrorStats::default();
    let mut normal_error = AngleStats::default();
    let mut shape = Vec::with_capacity(v);
    let mut blended = vec![[0.0f32; 3]; v];
    source.pass("compact: error", &mut |f, frame| {
        let w = &weights[f * t..(f + 1) * t];
        mesh.blend_into(w, &mut shape);
        for (j, (p, q)) in shape.iter().zip(frame).enumerate() {
            error.add(f, j, crate::output::distance(*p, *q));
        }
        let truth = vertex_normals(&shape, &mesh.triangles);
        blended.copy_from_slice(rest_normals);
        for (offsets, &wi) in normal_offsets.iter().zip(w) {
            for (b, o) in blended.iter_mut().zip(offsets) {
                for c in 0..3 {
                    b[c] += wi * o[c];
                }
            }
        }
        for (a, b) in blended.iter().zip(&truth) {
            normal_error.add(*a, *b);
        }
        Ok(())
    })?;
    Ok((error, normal_error))
}

/// `Dᵀ Q` (3·vertices × columns of Q) in one pass.
fn transpose_product(
    source: &mut dyn FrameSource,
    rest: &[[f32; 3]],
    q: &DMatrix<f64>,
    d: &mut Vec<f64>,
    what: &str,
) -> Result<DMatrix<f64>> {
    let cols = 3 * rest.len();
    let s = q.ncols();
    let mut z = DMatrix::<f64>::zeros(cols, s);
    source.pass(what, &mut |f, frame| {
        crate::output::offsets_into(frame, rest, d);
        for j in 0..s {
            let qf = q[(f, j)];
            if qf != 0.0 {
                for (zc, x) in z.column_mut(j).iter_mut().zip(d.iter()) {
                    *zc += qf * x;
                }
            }
        }
        Ok(())
    })?;
    Ok(z)
}

/// The `k` leading left singular vectors of `bt` (3·vertices × s) as rows: eigenvectors `u`
/// of `btᵀ bt`, mapped back by `bt u / σ`. Directions with no energy are dropped.
fn leading_directions(bt: &DMatrix<f64>, k: usize) -> Vec<Vec<f64>> {
    let gram = bt.transpose() * bt;
    let eig = SymmetricEigen::new(gram);
    let mut order: Vec<usize> = (0..eig.eigenvalues.len()).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let top = order
        .first()
        .map(|&i| eig.eigenvalues[i])
        .unwrap_or(0.0)
        .max(0.0);
    let mut basis = Vec::new();
    for &i in order.iter().take(k) {
        let s2 = eig.eigenvalues[i];
        if !(s2 > 1e-24 * top && s2 > 0.0) {
            break;
        }
        let direction = bt * eig.eigenvectors.column(i);
        let norm = direction.norm();
        if norm > 0.0 {
            basis.push(direction.iter().map(|x| x / norm).collect());
        }
    }
    basis
}

/// Normal offsets of every target by least squares over representative poses: at pose `p`
/// with weights `a_p` (the offset target's 1 included) the true normals `n_p` should be
/// `n₀ + Σ a_pi N_i`.
fn fit_normal_offsets(
    mesh: &Mesh,
    weights: &[f32],
    frames: usize,
    rest_normals: &[[f32; 3]],
) -> Vec<Vec<[f32; 3]>> {
    let t = mesh.morph_targets.len();
    let v = mesh.vertex_count();
    let mut poses: Vec<usize> = (0..NORMAL_POSES.min(frames))
        .map(|i| i * frames / NORMAL_POSES.min(frames))
        .collect();
    for i in 1..t {
        let column = |f: usize| weights[f * t + i];
        let lo = (0..frames).min_by(|&a, &b| column(a).total_cmp(&column(b)));
        let hi = (0..frames).max_by(|&a, &b| column(a).total_cmp(&column(b)));
        poses.extend(lo.into_iter().chain(hi));
    }
    poses.sort_unstable();
    poses.dedup();
    let mut gram = DMatrix::<f64>::zeros(t, t);
    let mut rhs = DMatrix::<f64>::zeros(t, 3 * v);
    let mut shape = Vec::with_capacity(v);
    for &f in &poses {
        let a = &weights[f * t..(f + 1) * t];
        mesh.blend_into(a, &mut shape);
        let normals = vertex_normals(&shape, &mesh.triangles);
        for i in 0..t {
            for j in 0..t {
                gram[(i, j)] += f64::from(a[i]) * f64::from(a[j]);
            }
            let ai = f64::from(a[i]);
            if ai == 0.0 {
                continue;
            }
            for (vtx, (nv, r)) in normals.iter().zip(rest_normals).enumerate() {
                for c in 0..3 {
                    rhs[(i, 3 * vtx + c)] += ai * f64::from(nv[c] - r[c]);
                }
            }
        }
    }
    // A small ridge: components that never move (constant weights) get no normal offset.
    let ridge = 1e-6 * (gram.trace() / t as f64).max(1e-12);
    for i in 0..t {
        gram[(i, i)] += ridge;
    }
    let solved = gram
        .clone()
        .cholesky()
        .map(|c| c.solve(&rhs))
        .unwrap_or_else(|| DMatrix::zeros(t, 3 * v));
    (0..t)
        .map(|i| to_vec3(solved.row(i).iter().copied()))
        .collect()
}

fn to_vec3(values: impl Iterator<Item = f64>) -> Vec<[f32; 3]> {
    let flat: Vec<f64> = values.collect();
    flat.chunks_exact(3)
        .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
        .collect()
}

/// A standard normal sample (xorshift64* and Box–Muller), deterministic.
fn gaussian(state: &mut u64) -> f32 {
    let mut next = || {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        let x = state.wrapping_mul(0x2545_f491_4f6c_dd1d);
        ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let (u1, u2) = (next(), next());
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::FramesInMemory;

    /// A 6×6 grid bent by two motions over 40 frames.
    fn take() -> (Mesh, Vec<[f32; 3]>) {
        let mut positions = Vec::new();
        for y in 0..6 {
            for x in 0..6 {
                positions.push([x as f32, y as f32, 0.0]);
            }
        }
        let mut triangles = Vec::new();
        for y in 0..5u32 {
            for x in 0..5u32 {
                let i = y * 6 + x;
                triangles.push([i, i + 1, i + 7]);
                triangles.push([i, i + 7, i + 6]);
            }
        }
        let rest = Mesh {
            positions,
            triangles,
            ..Mesh::default()
        };
        let mut frames = Vec::new();
        for f in 0..40 {
            let (a, b) = ((f as f32 * 0.3).sin(), (f as f32 * 0.17).cos() - 0.4);
            for p in &rest.positions {
                frames.push([p[0], p[1] + 0.2 * b * p[0], p[2] + a * (p[0] * 0.3).sin()]);
            }
        }
        (rest, frames)
    }

    #[test]
    fn low_rank_motion_is_exact_with_weights_in_the_unit_box() {
        let (rest, frames) = take();
        let mut src = FramesInMemory {
            vertex_count: 36,
            positions: &frames,
        };
        let c = compact(&mut src, &rest, 2).unwrap();
        assert_eq!(c.components(), 2);
        assert_eq!(c.targets[0].name, OFFSET_TARGET);
        assert_eq!(c.passes, 6);
        assert!(c.error.worst().0 < 1e-4, "{:?}", c.error.worst());
        let t = c.targets.len();
        for row in c.weights.chunks(t) {
            assert_eq!(row[0], 1.0);
            assert!(row[1..].iter().all(|w| (0.0..=1.0).contains(w)), "{row:?}");
        }
        // Each component spans its whole range: some frame at 0, some at 1.
        for i in 1..t {
            let col: Vec<f32> = c.weights.chunks(t).map(|r| r[i]).collect();
            assert!(col.iter().any(|&w| w < 1e-6) && col.iter().any(|&w| w > 1.0 - 1e-6));
        }
        // The linear normals follow the bending closely.
        assert!(
            c.normal_error.quantile(0.99) < 3.0,
            "{}",
            c.normal_error.quantile(0.99)
        );
        // One component cannot reproduce two motions, and says so.
        let c1 = compact(&mut src, &rest, 1).unwrap();
        assert!(c1.error.worst().0 > 1e-2);
    }

    #[test]
    fn a_still_take_compacts_to_its_offset() {
        let (rest, _) = take();
        let frames: Vec<[f32; 3]> = rest.positions.repeat(3);
        let mut src = FramesInMemory {
            vertex_count: 36,
            positions: &frames,
        };
        let c = compact(&mut src, &rest, 4).unwrap();
        assert_eq!(c.components(), 0);
        assert_eq!(c.weights, vec![1.0; 3]);
        assert_eq!(c.error.worst().0, 0.0);
    }
}
