//! The animations planned and encoded: every animation checked first (its frame count, key
//! times, curves bound to the mesh's morph targets, each frame of the exact form named as a
//! morph target of its own), then its keys and weights for every morph target of the file.

use std::collections::HashSet;

use serde_json::{json, Map, Value};

use super::glb::Builder;
use super::normals::normal_offsets;
use crate::animation::{Animation, AnimationData};
use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// One animation, checked and ready to encode.
pub(super) struct Plan<'a> {
    /// Key times, one per frame.
    times: Vec<f32>,
    kind: PlanKind<'a>,
}

pub(super) enum PlanKind<'a> {
    /// Per frame, one weight per morph target of the mesh (frame targets not included).
    Weights { rig_weights: Vec<f32> },
    /// Frames (`positions`, frame-major) stored as the morph targets
    /// `first_target .. first_target + frames`.
    Shapes {
        positions: &'a [[f32; 3]],
        first_target: usize,
    },
}

/// Checks every animation and collects the morph targets of the file: the mesh's, then one per
/// frame of each shapes animation. Nothing is encoded before all input is known to be good.
pub(super) fn plan_animations<'a>(
    mesh: &Mesh,
    animations: &'a [Animation],
    context: &str,
) -> Result<(Vec<Plan<'a>>, Vec<String>)> {
    let mut target_names: Vec<String> = mesh.morph_targets.iter().map(|t| t.name.clone()).collect();
    let mut taken: HashSet<String> = target_names.iter().cloned().collect();
    let mut plans = Vec::with_capacity(animations.len());
    for (a, anim) in animations.iter().enumerate() {
        let actx = animation_context(context, a, anim);
        if !anim.fps.is_finite() || anim.fps <= 0.0 {
            return Err(Error::invalid(
                actx,
                format!("the frame rate must be a positive number, not {}", anim.fps),
            ));
        }
        let (frames, kind) = match &anim.data {
            AnimationData::Weights { names, values } => plan_weights(&actx, mesh, names, values)?,
            AnimationData::Shapes {
                vertex_count,
                positions,
            } => {
                let frames = shape_frames(&actx, *vertex_count, positions, mesh.vertex_count())?;
                check_frame_offsets(&actx, mesh, positions)?;
                let first_target = target_names.len();
                target_names.extend(frame_names(frames, &mut taken));
                let kind = PlanKind::Shapes {
                    positions,
                    first_target,
                };
                (frames, kind)
            }
        };
        let times = key_times(&actx, frames, anim.fps)?;
        plans.push(Plan { times, kind });
    }
    Ok((plans, target_names))
}

/// A weights animation's frame count and its curves bound to the mesh's morph targets.
fn plan_weights<'a>(
    actx: &str,
    mesh: &Mesh,
    names: &[String],
    values: &[f32],
) -> Result<(usize, PlanKind<'a>)> {
    let frames = weight_frames(actx, names, values)?;
    let binding = crate::names::bind_curves(names, mesh).map_err(|e| e.in_context(actx))?;
    let k = names.len();
    let mut rig_weights = Vec::with_capacity(frames * mesh.morph_targets.len());
    for f in 0..frames {
        rig_weights.extend(binding.rig_weights(&values[f * k..(f + 1) * k]));
    }
    Ok((frames, PlanKind::Weights { rig_weights }))
}

/// Every frame of a shapes animation must be storable as a finite offset from the rest shape.
fn check_frame_offsets(actx: &str, mesh: &Mesh, positions: &[[f32; 3]]) -> Result<()> {
    for (f, frame) in positions.chunks_exact(mesh.vertex_count()).enumerate() {
        let mut deltas = frame_offsets(frame, &mesh.positions);
        if deltas.any(|d| d.iter().any(|c| !c.is_finite())) {
            return Err(Error::invalid(
                actx,
                format!("frame {f} is too far from the rest shape to store as an offset"),
            ));
        }
    }
    Ok(())
}

/// The key times of `frames` frames, which must increase and stay finite.
fn key_times(actx: &str, frames: usize, fps: f32) -> Result<Vec<f32>> {
    let times: Vec<f32> = (0..frames).map(|f| key_time(f, fps)).collect();
    if let Some(f) = times.windows(2).position(|w| w[1] <= w[0]) {
        return Err(Error::invalid(
            actx,
            format!(
                "frames {f} and {} fall on the same time at {fps} fps ({frames} frames)",
                f + 1,
            ),
        ));
    }
    if let Some(t) = times.last().filter(|t| !t.is_finite()) {
        return Err(Error::invalid(actx, format!("the last key time is {t}")));
    }
    Ok(times)
}

/// A weight per key for every morph target of the file (`target_count`), and the
/// interpolation: the rig's weights for a weights animation, one frame target at 1 per key for
/// a shapes animation.
fn key_weights(mesh: &Mesh, plan: &Plan, target_count: usize) -> (Vec<f32>, &'static str) {
    let frames = plan.times.len();
    let mut weights = vec![0.0f32; frames * target_count];
    match &plan.kind {
        PlanKind::Weights { rig_weights } => {
            let m = mesh.morph_targets.len();
            if m > 0 {
                for (out, rig) in weights
                    .chunks_exact_mut(target_count)
                    .zip(rig_weights.chunks_exact(m))
                {
                    out[..m].copy_from_slice(rig);
                }
            }
            (weights, "LINEAR")
        }
        PlanKind::Shapes { first_target, .. } => {
            for (f, out) in weights.chunks_exact_mut(target_count).enumerate() {
                out[first_target + f] = 1.0;
            }
            (weights, "STEP")
        }
    }
}

/// One glTF animation: a single `weights` channel on the node, its keys and weights encoded.
pub(super) fn encode_animation(
    b: &mut Builder,
    mesh: &Mesh,
    anim: &Animation,
    plan: &Plan,
    target_count: usize,
) -> Result<Value> {
    let (weights, interpolation) = key_weights(mesh, plan, target_count);
    let input = b.scalars(&plan.times, true)?;
    let output = b.scalars(&weights, false)?;
    let mut animation = Map::new();
    if !anim.name.is_empty() {
        animation.insert("name".into(), json!(anim.name));
    }
    animation.insert(
        "channels".into(),
        json!([{ "sampler": 0, "target": { "node": 0, "path": "weights" } }]),
    );
    animation.insert(
        "samplers".into(),
        json!([{ "input": input, "output": output, "interpolation": interpolation }]),
    );
    Ok(Value::Object(animation))
}

/// A frame's offsets from the rest positions.
pub(super) fn frame_offsets<'a>(
    frame: &'a [[f32; 3]],
    rest: &'a [[f32; 3]],
) -> impl Iterator<Item = [f32; 3]> + 'a {
    frame
        .iter()
        .zip(rest)
        .map(|(p, r)| [p[0] - r[0], p[1] - r[1], p[2] - r[2]])
}

/// The time of frame `f` at `fps`: `f / fps` rounded once to `f32` (the same value as the
/// `f32` division `f as f32 / fps` for fewer than 2^24 frames).
fn key_time(f: usize, fps: f32) -> f32 {
    (f as f64 / f64::from(fps)) as f32
}

/// `context` extended with the animation's name (or index when it has none).
fn animation_context(context: &str, index: usize, anim: &Animation) -> String {
    if anim.name.is_empty() {
        format!("{context}: animation {index}")
    } else {
        format!("{context}: animation '{}'", anim.name)
    }
}

/// Frame count of a weights animation, after checking its shape and values.
fn weight_frames(context: &str, names: &[String], values: &[f32]) -> Result<usize> {
    if names.is_empty() {
        return Err(Error::invalid(context, "the animation has no curves"));
    }
    if values.is_empty() || values.len() % names.len() != 0 {
        return Err(Error::invalid(
            context,
            format!(
                "{} values are not a whole number (at least one) of frames of {} curves",
                values.len(),
                names.len()
            ),
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            context,
            format!(
                "curve '{}' has the non-finite value {} in frame {}",
                names[i % names.len()],
                values[i],
                i / names.len()
            ),
        ));
    }
    Ok(values.len() / names.len())
}

/// Frame count of a shapes animation, after checking its shape and values against a mesh of
/// `mesh_vertices` vertices.
fn shape_frames(
    context: &str,
    vertex_count: usize,
    positions: &[[f32; 3]],
    mesh_vertices: usize,
) -> Result<usize> {
    if vertex_count != mesh_vertices {
        return Err(Error::vertex_count(
            context,
            "each frame",
            vertex_count,
            "the mesh",
            mesh_vertices,
        ));
    }
    if positions.is_empty() || positions.len() % vertex_count != 0 {
        return Err(Error::invalid(
            context,
            format!(
                "{} positions are not a whole number (at least one) of frames of {vertex_count} \
                 vertices",
                positions.len()
            ),
        ));
    }
    if let Some(i) = positions
        .iter()
        .position(|p| p.iter().any(|c| !c.is_finite()))
    {
        return Err(Error::invalid(
            context,
            format!(
                "vertex {} of frame {} has a non-finite coordinate {:?}",
                i % vertex_count,
                i / vertex_count,
                positions[i]
            ),
        ));
    }
    Ok(positions.len() / vertex_count)
}

/// Morph target names for the frames of one shapes animation: `frame0 .. frame{frames-1}`, or
/// all with the first suffix `.1`, `.2`, ... that makes none of them taken. The names are
/// recorded as taken.
fn frame_names(frames: usize, taken: &mut HashSet<String>) -> Vec<String> {
    let mut suffix = 0usize;
    loop {
        let names: Vec<String> = (0..frames)
            .map(|f| match suffix {
                0 => format!("frame{f}"),
                s => format!("frame{f}.{s}"),
            })
            .collect();
        if names.iter().all(|name| !taken.contains(name)) {
            taken.extend(names.iter().cloned());
            return names;
        }
        suffix += 1;
    }
}

/// Appends one morph target per frame of each shapes animation (the exact form).
pub(super) fn encode_frame_targets(
    b: &mut Builder,
    mesh: &Mesh,
    plans: &[Plan],
    rest_normals: &[[f32; 3]],
    targets: &mut Vec<Value>,
) -> Result<()> {
    let n = mesh.vertex_count();
    let mut deltas = Vec::with_capacity(n);
    for plan in plans {
        if let PlanKind::Shapes { positions, .. } = plan.kind {
            for frame in positions.chunks_exact(n) {
                deltas.clear();
                deltas.extend(frame_offsets(frame, &mesh.positions));
                let accessor = b.vec3(&deltas, true)?;
                let moved = normal_offsets(frame, &mesh.triangles, rest_normals);
                let normal_deltas = b.vec3(&moved, false)?;
                targets.push(json!({ "POSITION": accessor, "NORMAL": normal_deltas }));
            }
        }
    }
    Ok(())
}
