//! Procedural meshes for the benchmark (`--bench-synthetic N`): two face-like height fields of
//! about N vertices each. The source is a rig with morph targets and a weights animation (like
//! an ICT rig playing a performance); the target an exact-form per-frame animation (like a
//! retargeted output), so the benchmark runs both sampling paths.

use faceret::{Animation, AnimationData, Mesh, MorphTarget};

use crate::scene::Track;

/// Frames of the benchmark animation (4 s at 30 fps).
pub const FRAMES: usize = 120;

struct Shape {
    half_width: f32,
    half_height: f32,
    depth: f32,
    nose: f32,
}

/// A face-like grid of `side × side` vertices.
fn face(side: usize, s: &Shape) -> Mesh {
    let mut positions = Vec::with_capacity(side * side);
    for j in 0..side {
        for i in 0..side {
            let u = 2.0 * i as f32 / (side - 1) as f32 - 1.0;
            let v = 2.0 * j as f32 / (side - 1) as f32 - 1.0;
            let dome = s.depth * (1.0 - 0.55 * u * u - 0.35 * v * v);
            let nose = s.nose * (-((u / 0.12).powi(2) + ((v + 0.05) / 0.25).powi(2))).exp();
            positions.push([s.half_width * u, s.half_height * v, dome + nose]);
        }
    }
    let mut triangles = Vec::with_capacity(2 * (side - 1) * (side - 1));
    for j in 0..side - 1 {
        for i in 0..side - 1 {
            let a = (j * side + i) as u32;
            let b = a + 1;
            let c = a + side as u32;
            let d = c + 1;
            triangles.push([a, b, d]);
            triangles.push([a, d, c]);
        }
    }
    Mesh {
        positions,
        triangles,
        ..Mesh::default()
    }
}

/// Smooth displacement fields on the grid: jaw, smiles, brows, cheeks.
fn targets(mesh: &Mesh, s: &Shape) -> Vec<MorphTarget> {
    let bump = |u: f32, v: f32, cu: f32, cv: f32, r: f32| {
        (-(((u - cu) / r).powi(2) + ((v - cv) / r).powi(2))).exp()
    };
    let uv = |p: &[f32; 3]| (p[0] / s.half_width, p[1] / s.half_height);
    let field = |name: &str, f: &dyn Fn(f32, f32) -> [f32; 3]| MorphTarget {
        name: name.into(),
        deltas: mesh
            .positions
            .iter()
            .map(|p| {
                let (u, v) = uv(p);
                f(u, v)
            })
            .collect(),
    };
    vec![
        field("jawOpen", &|u, v| {
            let w = ((-0.1 - v) / 0.9).clamp(0.0, 1.0) * (1.0 - u * u).max(0.0);
            [0.0, -2.0 * w, -0.6 * w]
        }),
        field("mouthSmile_L", &|u, v| {
            let w = bump(u, v, 0.3, -0.5, 0.25);
            [0.6 * w, 0.5 * w, 0.0]
        }),
        field("mouthSmile_R", &|u, v| {
            let w = bump(u, v, -0.3, -0.5, 0.25);
            [-0.6 * w, 0.5 * w, 0.0]
        }),
        field("browInnerUp", &|u, v| {
            [0.0, 0.8 * bump(u, v, 0.0, 0.45, 0.3), 0.0]
        }),
        field("cheekPuff", &|u, v| {
            let w = bump(u, v, 0.45, -0.25, 0.25) + bump(u, v, -0.45, -0.25, 0.25);
            [0.0, 0.0, 0.9 * w]
        }),
        field("mouthPucker", &|u, v| {
            [0.0, 0.0, 1.2 * bump(u, v, 0.0, -0.5, 0.2)]
        }),
    ]
}

fn curve(t: f32, k: usize) -> f32 {
    let phase = k as f32 * 1.7;
    (0.5 + 0.5 * (t * (1.3 + 0.4 * k as f32) + phase).sin()).powi(2)
}

/// The benchmark pair: (source rig playing weights, target with per-frame shapes).
pub fn bench_pair(vertices: usize) -> anyhow::Result<(Track, Track)> {
    let side = ((vertices.max(16) as f64).sqrt().round() as usize).max(4);
    let fps = 30.0f32;
    let src_shape = Shape {
        half_width: 7.2,
        half_height: 10.8,
        depth: 4.0,
        nose: 2.0,
    };
    let dst_shape = Shape {
        half_width: 8.1,
        half_height: 11.4,
        depth: 4.6,
        nose: 2.7,
    };
    let mut source = face(side, &src_shape);
    source.morph_targets = targets(&source, &src_shape);
    let names: Vec<String> = source
        .morph_targets
        .iter()
        .map(|t| t.name.clone())
        .collect();
    let values: Vec<f32> = (0..FRAMES)
        .flat_map(|f| {
            let t = f as f32 / fps;
            (0..names.len()).map(move |k| curve(t, k))
        })
        .collect();
    let source_anim = Animation {
        name: "bench".into(),
        fps,
        data: AnimationData::Weights {
            names: names.clone(),
            values: values.clone(),
        },
    };
    let mut target = face(side, &dst_shape);
    target.morph_targets = targets(&target, &dst_shape);
    let k = names.len();
    let mut positions = Vec::with_capacity(FRAMES * target.vertex_count());
    let mut frame = Vec::new();
    for f in 0..FRAMES {
        target.blend_into(&values[f * k..(f + 1) * k], &mut frame);
        positions.extend_from_slice(&frame);
    }
    let vertex_count = target.vertex_count();
    target.morph_targets.clear();
    let target_anim = Animation {
        name: "bench_retargeted".into(),
        fps,
        data: AnimationData::Shapes {
            vertex_count,
            positions,
        },
    };
    let label = |what: &str, m: &Mesh| format!("synthetic {what} ({} vertices)", m.vertex_count());
    let source_label = label("source", &source);
    let target_label = label("target", &target);
    Ok((
        Track::new(None, source_label, source, Some(source_anim))?,
        Track::new(None, target_label, target, Some(target_anim))?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bench_pair_has_the_asked_size_and_moves() {
        let (mut s, mut t) = bench_pair(9409).unwrap();
        assert_eq!(s.vertex_count(), 9409);
        assert_eq!(t.vertex_count(), 9409);
        assert_eq!(s.rig().triangle_count(), 2 * 96 * 96);
        assert_eq!((s.frame_count(), t.frame_count()), (FRAMES, FRAMES));
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for track in [&mut s, &mut t] {
            track.fill(0, &mut a);
            track.fill(40, &mut b);
            assert_ne!(a, b);
            assert!(a.iter().flatten().all(|c| c.is_finite()));
        }
    }
}
