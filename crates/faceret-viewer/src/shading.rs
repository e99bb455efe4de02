//! Per-vertex data the views draw: smooth normals (recomputed every frame, shared across the
//! copies a UV seam makes of a vertex), region colours, the error heatmap's colour map and
//! per-vertex errors.

use std::collections::HashMap;

/// Area-weighted smooth vertex normals of `positions` over `triangles`, written into `out`.
/// Vertices on no (non-degenerate) triangle get +Z. Bad indices are skipped.
pub fn smooth_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]], out: &mut Vec<[f32; 3]>) {
    face_normal_sums(positions, triangles, out);
    out.iter_mut().for_each(normalise);
}

/// [`smooth_normals`] with the vertices [`seam_welds`] groups sharing one normal: the sum of
/// their faces' normals. A mesh split at its UV seams (glTF files are, one vertex per UV)
/// would otherwise show each seam as a crease.
pub fn welded_normals(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    welds: &[u32],
    out: &mut Vec<[f32; 3]>,
) {
    face_normal_sums(positions, triangles, out);
    if welds.len() != out.len() {
        out.iter_mut().for_each(normalise);
        return;
    }
    // Each group's sum lands on its first vertex (welds[v] <= v), is normalised there, then
    // copied back to the others.
    for v in 0..out.len() {
        let first = welds[v] as usize;
        if first != v {
            let n = out[v];
            let o = &mut out[first];
            o[0] += n[0];
            o[1] += n[1];
            o[2] += n[2];
        }
    }
    for v in 0..out.len() {
        let first = welds[v] as usize;
        if first == v {
            normalise(&mut out[v]);
        } else {
            out[v] = out[first];
        }
    }
}

/// Two vertices closer than this share a normal, relative to the mesh's bounding-box
/// diagonal: the copies a UV seam makes sit at the same place, different vertices do not.
const WELD_DISTANCE: f32 = 1e-5;
/// ... and only when the sides of the seam face alike at rest (their own normals within 60°):
/// back-to-back surfaces and hard edges split on purpose stay apart.
const WELD_MIN_COSINE: f32 = 0.5;

/// For each vertex, the first vertex it shares a normal with (itself when none): vertices at
/// the same position (within [`WELD_DISTANCE`] of the mesh's size) whose rest normals agree
/// (within 60°). Computed once per mesh from its rest shape.
pub fn seam_welds(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<u32> {
    let mut normals = Vec::new();
    smooth_normals(positions, triangles, &mut normals);
    let tolerance = WELD_DISTANCE * bounding_diagonal(positions);
    let mut welds: Vec<u32> = (0..positions.len() as u32).collect();
    if !(tolerance > 0.0 && tolerance.is_finite()) {
        return welds;
    }
    let cell = |p: &[f32; 3]| p.map(|c| (c / tolerance).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (v, p) in positions.iter().enumerate() {
        if !p.iter().all(|c| c.is_finite()) {
            continue;
        }
        let [x, y, z] = cell(p);
        let near = |&u: &u32| {
            let q = positions[u as usize];
            let d = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>().sqrt();
            let (a, b) = (normals[v], normals[u as usize]);
            d <= tolerance && a[0] * b[0] + a[1] * b[1] + a[2] * b[2] >= WELD_MIN_COSINE
        };
        let found = (-1..=1)
            .flat_map(|dx| (-1..=1).flat_map(move |dy| (-1..=1).map(move |dz| [dx, dy, dz])))
            .filter_map(|[dx, dy, dz]| grid.get(&[x + dx, y + dy, z + dz]))
            .flat_map(|firsts| firsts.iter().copied())
            .find(near);
        match found {
            Some(first) => welds[v] = first,
            None => grid.entry([x, y, z]).or_default().push(v as u32),
        }
    }
    welds
}

fn bounding_diagonal(positions: &[[f32; 3]]) -> f32 {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in positions.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f32>().sqrt()
}

fn normalise(o: &mut [f32; 3]) {
    let len = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
    *o = if len > 1e-20 && len.is_finite() {
        [o[0] / len, o[1] / len, o[2] / len]
    } else {
        [0.0, 0.0, 1.0]
    };
}

/// Each vertex's sum of its faces' normals (twice their areas), unnormalised.
fn face_normal_sums(positions: &[[f32; 3]], triangles: &[[u32; 3]], out: &mut Vec<[f32; 3]>) {
    out.clear();
    out.resize(positions.len(), [0.0; 3]);
    let n = positions.len();
    for t in triangles {
        let [a, b, c] = t.map(|i| i as usize);
        if a >= n || b >= n || c >= n {
            continue;
        }
        let (pa, pb, pc) = (positions[a], positions[b], positions[c]);
        let e1 = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
        let e2 = [pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]];
        // The cross product's length is twice the area: area weighting for free.
        let f = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for v in [a, b, c] {
            let o = &mut out[v];
            o[0] += f[0];
            o[1] += f[1];
            o[2] += f[2];
        }
    }
}

/// An sRGB colour with components in [0, 1].
pub type Rgb = [f32; 3];

/// The colour the renderer is fed: decoded with gamma 2 (its shader encodes with a square
/// root, which software OpenGL computes much faster than sRGB's pow).
pub fn to_linear(c: Rgb) -> Rgb {
    c.map(|x| x * x)
}

/// Light skin-like grey of the source character.
pub const SOURCE_COLOR: Rgb = [0.86, 0.78, 0.72];
/// Light blue-grey of the target character.
pub const TARGET_COLOR: Rgb = [0.72, 0.79, 0.88];

/// A distinct colour for landmark region `k`: hues spread by the golden angle, two
/// alternating lightness levels so neighbouring indices differ.
pub fn region_color(k: usize) -> Rgb {
    let hue = (k as f32 * 0.618_034).fract();
    let (s, v) = if k % 2 == 0 {
        (0.55, 0.95)
    } else {
        (0.7, 0.78)
    };
    hsv(hue, s, v)
}

fn hsv(h: f32, s: f32, v: f32) -> Rgb {
    let h6 = h.rem_euclid(1.0) * 6.0;
    let i = h6.floor();
    let f = h6 - i;
    let p = v * (1.0 - s);
    let q = v * (1.0 - s * f);
    let t = v * (1.0 - s * (1.0 - f));
    match i as u32 % 6 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// Stops of the heatmap colour map (low → high): dark blue, cyan, green, yellow, red.
const HEAT: [Rgb; 5] = [
    [0.10, 0.15, 0.55],
    [0.10, 0.65, 0.90],
    [0.35, 0.80, 0.35],
    [0.98, 0.85, 0.20],
    [0.85, 0.12, 0.10],
];

/// The heatmap colour of `t` in [0, 1] (clamped; NaN counts as 0).
pub fn heat_color(t: f32) -> Rgb {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (HEAT.len() - 1) as f32;
    let i = (x.floor() as usize).min(HEAT.len() - 2);
    let f = x - i as f32;
    let (a, b) = (HEAT[i], HEAT[i + 1]);
    [0, 1, 2].map(|c| a[c] + (b[c] - a[c]) * f)
}

/// Per-vertex distance between two frames of the same mesh, times `scale` (e.g. 10 for cm →
/// mm), written into `out`. `None` when the vertex counts differ.
pub fn vertex_errors(a: &[[f32; 3]], b: &[[f32; 3]], scale: f32, out: &mut Vec<f32>) -> Option<()> {
    if a.len() != b.len() {
        return None;
    }
    out.clear();
    out.extend(a.iter().zip(b).map(|(p, q)| {
        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() * scale
    }));
    Some(())
}

/// A "nice" upper end for a colour legend: the next of 1, 1.5, 2, 2.5, 3, 4, 5, 6, 8 × 10^k at
/// or above `x`.
pub fn nice_ceiling(x: f32) -> f32 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let k = x.log10().floor();
    let base = 10f32.powf(k);
    for m in [1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0] {
        if m * base >= x * (1.0 - 1e-6) {
            return m * base;
        }
    }
    10.0 * base
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normals_of_a_flat_square_point_up_and_are_unit() {
        let pos = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [5.0, 5.0, 5.0],
        ];
        let tri = [[0, 1, 2], [0, 2, 3], [0, 1, 99]];
        let mut n = Vec::new();
        smooth_normals(&pos, &tri, &mut n);
        assert_eq!(n.len(), 5);
        for v in &n[..4] {
            assert!((v[2] - 1.0).abs() < 1e-6);
        }
        assert_eq!(n[4], [0.0, 0.0, 1.0], "an unused vertex gets a default");
    }

    #[test]
    fn normals_are_area_weighted() {
        // A big triangle in the XY plane and a small one in the XZ plane share vertex 0.
        let pos = [
            [0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0],
            [0.0, 10.0, 0.0],
            [0.0, 0.0, 0.1],
            [0.1, 0.0, 0.0],
        ];
        let tri = [[0, 1, 2], [0, 3, 4]];
        let mut n = Vec::new();
        smooth_normals(&pos, &tri, &mut n);
        assert!(n[0][2] > 0.99, "{:?}", n[0]);
        assert!(n[0][1].abs() > 1e-5, "the small face still counts a little");
    }

    /// A strip folded along x = 1 and cut there, as a UV seam cuts a glTF mesh: vertices 2, 3
    /// and their copies 4, 5 sit at the same place.
    fn seam_strip() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let pos = vec![
            [0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [2.0, 0.0, 0.5],
            [2.0, 1.0, 0.5],
        ];
        let tri = vec![[0, 2, 1], [1, 2, 3], [4, 6, 5], [5, 6, 7]];
        (pos, tri)
    }

    #[test]
    fn seam_copies_share_one_normal() {
        let (pos, tri) = seam_strip();
        let welds = seam_welds(&pos, &tri);
        assert_eq!(welds, [0, 1, 2, 3, 2, 3, 6, 7]);
        let (mut plain, mut welded) = (Vec::new(), Vec::new());
        smooth_normals(&pos, &tri, &mut plain);
        welded_normals(&pos, &tri, &welds, &mut welded);
        // Unwelded, the two sides of the seam disagree (a crease); welded, both copies get
        // the normal of the whole fold, between the two sides'.
        assert!(plain[2] != plain[4]);
        assert_eq!(welded[2], welded[4]);
        assert_eq!(welded[3], welded[5]);
        for k in [0, 6] {
            assert_eq!(
                welded[k], plain[k],
                "vertices off the seam are as they were"
            );
        }
        let bend = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        assert!(bend(welded[2], plain[2]) < 1.0 - 1e-4 && bend(welded[2], plain[6]) > 0.8);
        let len = welded[2].iter().map(|c| c * c).sum::<f32>().sqrt();
        assert!((len - 1.0).abs() < 1e-6);
    }

    #[test]
    fn back_to_back_and_distant_vertices_stay_apart() {
        // A quad and its copy facing the other way (a two-sided card).
        let pos = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.001],
        ];
        let tri = vec![[0, 1, 2], [3, 5, 4], [6, 1, 2]];
        let welds = seam_welds(&pos, &tri);
        assert_eq!(welds[3..6], [3, 4, 5], "opposite normals: not welded");
        assert_eq!(welds[6], 6, "1e-3 of the size away: another vertex");
        // A bad index or a NaN does not panic; a mesh of one point welds nothing.
        assert_eq!(seam_welds(&[[0.0; 3]], &[[0, 0, 9]]), [0]);
        let welds = seam_welds(&[[f32::NAN; 3], [0.0; 3], [1.0; 3]], &[]);
        assert_eq!(welds, [0, 1, 2]);
        let mut n = Vec::new();
        welded_normals(&pos, &tri, &[0, 1], &mut n);
        assert_eq!(n.len(), pos.len(), "welds of another mesh are ignored");
    }

    #[test]
    fn heat_colors_run_from_blue_to_red_and_clamp() {
        let close = |a: Rgb, b: Rgb| (0..3).all(|c| (a[c] - b[c]).abs() < 1e-6);
        assert!(close(heat_color(0.0), HEAT[0]));
        assert!(close(heat_color(1.0), HEAT[4]));
        assert!(close(heat_color(-3.0), HEAT[0]));
        assert!(close(heat_color(f32::NAN), HEAT[0]));
        assert!(close(heat_color(7.0), HEAT[4]));
        let mid = heat_color(0.125);
        for c in 0..3 {
            assert!((mid[c] - 0.5 * (HEAT[0][c] + HEAT[1][c])).abs() < 1e-6);
        }
    }

    #[test]
    fn region_colors_differ_between_neighbours() {
        for k in 0..87 {
            let (a, b) = (region_color(k), region_color(k + 1));
            let d: f32 = (0..3).map(|c| (a[c] - b[c]).abs()).sum();
            assert!(d > 0.1, "{k}");
            assert!(a.iter().all(|c| (0.0..=1.0).contains(c)));
        }
    }

    #[test]
    fn errors_in_millimetres_and_nice_legend_ends() {
        let a = [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]];
        let b = [[0.3, 0.4, 0.0], [1.0, 1.0, 1.0]];
        let mut e = Vec::new();
        vertex_errors(&a, &b, 10.0, &mut e).unwrap();
        assert!((e[0] - 5.0).abs() < 1e-5 && e[1] == 0.0);
        assert!(vertex_errors(&a, &b[..1], 10.0, &mut e).is_none());
        assert_eq!(nice_ceiling(0.0), 1.0);
        assert_eq!(nice_ceiling(3.2), 4.0);
        assert_eq!(nice_ceiling(0.42), 0.5);
        assert_eq!(nice_ceiling(2.0), 2.0);
        assert_eq!(nice_ceiling(11.0), 15.0);
        assert_eq!(nice_ceiling(30.2), 40.0);
        assert_eq!(nice_ceiling(8.5), 10.0);
        assert_eq!(nice_ceiling(f32::NAN), 1.0);
    }
}
