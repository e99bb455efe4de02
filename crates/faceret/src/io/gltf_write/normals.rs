//! Smooth vertex normals and their change between two shapes: the rest mesh's `NORMAL` and
//! every morph target's `NORMAL` offsets.

use crate::mesh::Mesh;

/// The change of the smooth normals from `rest_normals` to those of `positions`.
pub fn normal_offsets(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    rest_normals: &[[f32; 3]],
) -> Vec<[f32; 3]> {
    vertex_normals(positions, triangles)
        .iter()
        .zip(rest_normals)
        .map(|(m, r)| [m[0] - r[0], m[1] - r[1], m[2] - r[2]])
        .collect()
}

/// Area-weighted vertex normals of the rest shape ([`vertex_normals`] of its positions).
pub(crate) fn smooth_normals(mesh: &Mesh) -> Vec<[f32; 3]> {
    vertex_normals(&mesh.positions, &mesh.triangles)
}

/// Area-weighted vertex normals: the sum of the (unnormalised) face normals of the triangles
/// around each vertex, normalised. Vertices with no area around them (unused or only in
/// degenerate triangles) get +Z, since glTF requires unit normals. Triangle indices must be in
/// range (out-of-range ones are skipped).
pub fn vertex_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut sums = vec![[0.0f64; 3]; positions.len()];
    let n = positions.len();
    let p = |i: u32| positions[i as usize].map(f64::from);
    for t in triangles {
        if t.iter().any(|&i| i as usize >= n) {
            continue;
        }
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        for &i in t {
            let s = &mut sums[i as usize];
            s[0] += n[0];
            s[1] += n[1];
            s[2] += n[2];
        }
    }
    sums.iter()
        .map(|s| {
            let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
            if len > 0.0 && len.is_finite() {
                [
                    (s[0] / len) as f32,
                    (s[1] / len) as f32,
                    (s[2] / len) as f32,
                ]
            } else {
                [0.0, 0.0, 1.0]
            }
        })
        .collect()
}
