//! Per-vertex data the views draw: smooth normals (recomputed every frame), region colours,
//! the error heatmap's colour map and per-vertex errors.

/// Area-weighted smooth vertex normals of `positions` over `triangles`, written into `out`.
/// Vertices on no (non-degenerate) triangle get +Z. Bad indices are skipped.
pub fn smooth_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]], out: &mut Vec<[f32; 3]>) {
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
    for o in out.iter_mut() {
        let len = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
        *o = if len > 1e-20 && len.is_finite() {
            [o[0] / len, o[1] / len, o[2] / len]
        } else {
            [0.0, 0.0, 1.0]
        };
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
