//! Picking: which vertex is under the cursor (ray against the triangles, front-most hit), and
//! which of a set of projected points (the landmarks) is nearest the cursor.

use crate::camera::{Ray, ScreenPoint};

/// A hit of a ray on the mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pick {
    /// The vertex of the hit triangle nearest the hit point.
    pub vertex: u32,
    pub triangle: usize,
    /// Distance along the ray.
    pub t: f32,
    pub point: [f32; 3],
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = sub(a, b);
    dot(d, d)
}

/// Möller–Trumbore, both sides: the distance along the ray to triangle (a, b, c), if hit in
/// front of the origin.
pub fn ray_triangle(ray: &Ray, a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> Option<f32> {
    let e1 = sub(b, a);
    let e2 = sub(c, a);
    let p = cross(ray.dir, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-12 {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(ray.origin, a);
    let u = dot(s, p) * inv;
    if !(-1e-6..=1.0 + 1e-6).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(ray.dir, q) * inv;
    if v < -1e-6 || u + v > 1.0 + 1e-6 {
        return None;
    }
    let t = dot(e2, q) * inv;
    (t > 0.0).then_some(t)
}

/// The front-most triangle the ray hits and, of its corners, the vertex nearest the hit.
/// Triangles with indices past `positions` are skipped (never a panic).
pub fn pick_vertex(positions: &[[f32; 3]], triangles: &[[u32; 3]], ray: &Ray) -> Option<Pick> {
    let mut best: Option<(f32, usize)> = None;
    for (i, tri) in triangles.iter().enumerate() {
        let (Some(&a), Some(&b), Some(&c)) = (
            positions.get(tri[0] as usize),
            positions.get(tri[1] as usize),
            positions.get(tri[2] as usize),
        ) else {
            continue;
        };
        if let Some(t) = ray_triangle(ray, a, b, c) {
            if best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, i));
            }
        }
    }
    let (t, triangle) = best?;
    let point = [0, 1, 2].map(|k| ray.origin[k] + t * ray.dir[k]);
    let vertex = triangles[triangle].iter().copied().min_by(|&x, &y| {
        dist2(positions[x as usize], point).total_cmp(&dist2(positions[y as usize], point))
    })?;
    Some(Pick {
        vertex,
        triangle,
        t,
        point,
    })
}

/// Of the projected points (`None` = not visible), the one nearest (`x`, `y`) within
/// `radius` pixels; on a tie the nearer to the camera, then the lower index.
pub fn nearest_on_screen(
    points: &[Option<ScreenPoint>],
    x: f32,
    y: f32,
    radius: f32,
) -> Option<usize> {
    let r2 = radius * radius;
    let mut best: Option<(f32, f32, usize)> = None;
    for (i, p) in points.iter().enumerate() {
        let Some(p) = p else { continue };
        let d2 = (p.x - x).powi(2) + (p.y - y).powi(2);
        if d2 > r2 {
            continue;
        }
        let better = match best {
            None => true,
            Some((bd, bz, _)) => d2 < bd || (d2 == bd && p.depth < bz),
        };
        if better {
            best = Some((d2, p.depth, i));
        }
    }
    best.map(|(_, _, i)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Bounds, OrbitCamera};

    /// Two unit squares facing +Z, one at z = 0 and one at z = 1 (in front), offset in x.
    fn two_layers() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let mut pos = Vec::new();
        let mut tri = Vec::new();
        for (z, x0) in [(0.0f32, 0.0f32), (1.0, 0.5)] {
            let b = pos.len() as u32;
            pos.extend([
                [x0, 0.0, z],
                [x0 + 1.0, 0.0, z],
                [x0 + 1.0, 1.0, z],
                [x0, 1.0, z],
            ]);
            tri.extend([[b, b + 1, b + 2], [b, b + 2, b + 3]]);
        }
        (pos, tri)
    }

    fn down_z(x: f32, y: f32) -> Ray {
        Ray {
            origin: [x, y, 10.0],
            dir: [0.0, 0.0, -1.0],
        }
    }

    #[test]
    fn ray_triangle_hits_inside_and_misses_outside() {
        let (a, b, c) = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        assert!((ray_triangle(&down_z(0.2, 0.2), a, b, c).unwrap() - 10.0).abs() < 1e-6);
        assert_eq!(ray_triangle(&down_z(0.8, 0.8), a, b, c), None);
        // Behind the origin: no hit.
        let away = Ray {
            origin: [0.2, 0.2, 10.0],
            dir: [0.0, 0.0, 1.0],
        };
        assert_eq!(ray_triangle(&away, a, b, c), None);
        // Parallel to the triangle: no hit.
        let flat = Ray {
            origin: [0.2, 0.2, 0.0],
            dir: [1.0, 0.0, 0.0],
        };
        assert_eq!(ray_triangle(&flat, a, b, c), None);
    }

    #[test]
    fn pick_takes_the_front_layer_and_its_nearest_corner() {
        let (pos, tri) = two_layers();
        // Over both layers: the front one (z = 1, vertices 4..8) wins; nearest corner 4.
        let p = pick_vertex(&pos, &tri, &down_z(0.6, 0.1)).unwrap();
        assert_eq!(p.vertex, 4);
        assert!((p.t - 9.0).abs() < 1e-5);
        // Only the back layer there.
        let p = pick_vertex(&pos, &tri, &down_z(0.1, 0.9)).unwrap();
        assert_eq!(p.vertex, 3);
        assert_eq!(pick_vertex(&pos, &tri, &down_z(5.0, 5.0)), None);
        // Bad indices are skipped, not a panic.
        assert_eq!(pick_vertex(&pos, &[[0, 1, 99]], &down_z(0.2, 0.2)), None);
    }

    #[test]
    fn picking_through_the_camera_finds_the_vertex_under_its_projection() {
        let (pos, tri) = two_layers();
        let bounds = Bounds::of(&pos);
        let mut cam = OrbitCamera::default();
        cam.orbit(-30.0, 20.0);
        let vp = cam.view_projection(&bounds, 500.0, 400.0);
        for v in [4usize, 6, 7] {
            // Aim a little inside the front square, next to vertex v.
            let centre = [1.0f32, 0.5, 1.0];
            let q = [0, 1, 2].map(|k| pos[v][k] * 0.96 + centre[k] * 0.04);
            let s = vp.project(q).unwrap();
            let hit = pick_vertex(&pos, &tri, &vp.ray(s.x, s.y)).unwrap();
            assert_eq!(hit.vertex as usize, v);
        }
    }

    #[test]
    fn nearest_on_screen_respects_radius_visibility_and_depth() {
        let pt = |x, y, depth| Some(ScreenPoint { x, y, depth });
        let points = [
            pt(10.0, 10.0, 0.5),
            None,
            pt(13.0, 10.0, 0.2),
            pt(13.0, 10.0, 0.1),
        ];
        assert_eq!(nearest_on_screen(&points, 11.0, 10.0, 5.0), Some(0));
        assert_eq!(nearest_on_screen(&points, 13.0, 10.0, 5.0), Some(3));
        assert_eq!(nearest_on_screen(&points, 40.0, 40.0, 5.0), None);
        assert_eq!(nearest_on_screen(&[None, None], 0.0, 0.0, 100.0), None);
    }
}
