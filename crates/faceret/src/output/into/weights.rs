//! What the new animation plays: the weights of the face's own targets and of the meshes that
//! follow it, or of the new targets; the avatar's own animations of the face given zeros for
//! the new targets; and the animation appended.

use std::collections::HashMap;

use serde_json::{json, Map, Value};

use super::avatar::Avatar;
use super::face::FaceMesh;
use super::gltf_json::{array, mesh_name, push, target_names};
use super::targets::add_targets;
use super::writer::Writer;
use crate::error::{Error, Result};
use crate::mesh::MorphTarget;
use crate::names::canonical_name;

/// What the new animation plays, before it is encoded.
pub(super) struct Drive {
    /// (node, frames × the mesh's targets) for each weights channel.
    pub(super) channels: Vec<(usize, Vec<f32>)>,
    /// (mesh name, morph targets of it driven) for the report.
    pub(super) driven: Vec<(String, usize)>,
    /// Morph targets appended to the face mesh.
    pub(super) added_targets: usize,
    /// `STEP` keys rather than `LINEAR`.
    step: bool,
}

/// The parts of [`IntoForm::Targets`] that describe the new morph targets.
pub(super) struct NewTargets<'a> {
    pub(super) targets: &'a [MorphTarget],
    pub(super) normal_offsets: &'a [Vec<[f32; 3]>],
    pub(super) weights: &'a [f32],
}

/// [`IntoForm::Rig`]: the face's own targets get `weights`, and every other mesh with targets
/// of the same names follows.
pub(super) fn drive_rig(
    avatar: &Avatar,
    face: &FaceMesh,
    frames: usize,
    weights: &[f32],
    ctx: &str,
) -> Result<Drive> {
    let face_targets = face.placed.morph_targets.len();
    if face_targets == 0 || weights.len() != frames * face_targets {
        return Err(Error::invalid(
            ctx,
            format!(
                "{} rig weights are not {frames} frames of the face's {face_targets} morph \
                 targets",
                weights.len()
            ),
        ));
    }
    let mut drive = Drive {
        channels: face.nodes.iter().map(|&n| (n, weights.to_vec())).collect(),
        driven: vec![(face.name.clone(), face_targets)],
        added_targets: 0,
        step: false,
    };
    add_followers(avatar, face, frames, weights, &mut drive);
    Ok(drive)
}

/// Channels for every mesh other than the face that has morph targets named like the face's
/// (teeth, eyes): each such target plays its namesake's weights, the others stay at 0.
fn add_followers(
    avatar: &Avatar,
    face: &FaceMesh,
    frames: usize,
    weights: &[f32],
    drive: &mut Drive,
) {
    let face_targets = face.placed.morph_targets.len();
    let by_name: HashMap<String, usize> = face
        .placed
        .morph_targets
        .iter()
        .enumerate()
        .map(|(i, t)| (canonical_name(&t.name), i))
        .rev()
        .collect();
    for (m, mesh) in array(&avatar.json, "meshes").iter().enumerate() {
        if m == face.mesh {
            continue;
        }
        let names = target_names(mesh, array(mesh, "primitives"));
        let map: Vec<Option<usize>> = names
            .iter()
            .map(|n| by_name.get(&canonical_name(n)).copied())
            .collect();
        let hits = map.iter().flatten().count();
        let nodes = avatar.nodes_of(m);
        if hits == 0 || nodes.is_empty() {
            continue;
        }
        let mut mw = Vec::with_capacity(frames * names.len());
        for row in weights.chunks_exact(face_targets) {
            mw.extend(map.iter().map(|s| s.map_or(0.0, |i| row[i])));
        }
        for node in nodes {
            drive.channels.push((node, mw.clone()));
        }
        drive.driven.push((mesh_name(mesh, m), hits));
    }
}

/// [`IntoForm::Targets`]: the new targets appended to the face mesh, played by their weights
/// while the face's own targets stay at 0.
pub(super) fn drive_new_targets(
    w: &mut Writer,
    face: &FaceMesh,
    frames: usize,
    new: &NewTargets,
    step: bool,
    ctx: &str,
) -> Result<Drive> {
    check_new_targets(face, frames, new, ctx)?;
    add_targets(w, face, new.targets, new.normal_offsets)?;
    let face_targets = face.placed.morph_targets.len();
    let t = new.targets.len();
    let total = face_targets + t;
    let mut mw = vec![0.0f32; frames * total];
    for (out, row) in mw.chunks_exact_mut(total).zip(new.weights.chunks_exact(t)) {
        out[face_targets..].copy_from_slice(row);
    }
    Ok(Drive {
        channels: face.nodes.iter().map(|&n| (n, mw.clone())).collect(),
        driven: vec![(face.name.clone(), t)],
        added_targets: t,
        step,
    })
}

/// The new targets, their normals and weights must fit the face and `frames`, and be finite.
fn check_new_targets(face: &FaceMesh, frames: usize, new: &NewTargets, ctx: &str) -> Result<()> {
    let t = new.targets.len();
    let v = face.placed.vertex_count();
    if t == 0
        || new.weights.len() != frames * t
        || new.normal_offsets.len() != t
        || new.targets.iter().any(|x| x.deltas.len() != v)
        || new.normal_offsets.iter().any(|x| x.len() != v)
    {
        return Err(Error::invalid(
            ctx,
            "the new morph targets, their normals and weights do not match the face",
        ));
    }
    if new.weights.iter().any(|x| !x.is_finite())
        || new
            .targets
            .iter()
            .flat_map(|x| &x.deltas)
            .flatten()
            .any(|c| !c.is_finite())
    {
        return Err(Error::invalid(ctx, "the new morph targets are not finite"));
    }
    Ok(())
}

/// Whatever gives a weight per face target gets zeros for the `added` ones: the face's nodes'
/// own default weights and the avatar's animations of the face.
pub(super) fn make_room_for_new_targets(
    avatar: &Avatar,
    w: &mut Writer,
    face: &FaceMesh,
    added: usize,
) -> Result<()> {
    for &node in &face.nodes {
        if let Some(Value::Array(nw)) = w.json["nodes"][node].get_mut("weights") {
            nw.extend(std::iter::repeat_n(json!(0.0), added));
        }
    }
    let face_targets = face.placed.morph_targets.len();
    extend_weight_animations(avatar, w, face, face_targets, added)
}

/// Key times `frame / fps` of `frames` frames, rounded once to `f32`; they must increase and
/// stay finite.
pub(super) fn animation_key_times(frames: usize, fps: f32, ctx: &str) -> Result<Vec<f32>> {
    let times: Vec<f32> = (0..frames)
        .map(|f| (f as f64 / f64::from(fps)) as f32)
        .collect();
    if times.windows(2).any(|p| p[1] <= p[0]) || times.iter().any(|t| !t.is_finite()) {
        return Err(Error::invalid(
            ctx,
            format!("{frames} frames at {fps} fps do not give increasing key times"),
        ));
    }
    Ok(times)
}

/// Appends the new glTF animation: one sampler and `weights` channel per driven node, all on
/// the same key times.
pub(super) fn add_animation(
    w: &mut Writer,
    name: &str,
    times: &[f32],
    drive: &Drive,
) -> Result<()> {
    let input = w.scalars(times, true)?;
    let mut samplers = Vec::new();
    let mut gl_channels = Vec::new();
    for (node, weights) in &drive.channels {
        let output = w.scalars(weights, false)?;
        gl_channels.push(json!({
            "sampler": samplers.len(),
            "target": { "node": node, "path": "weights" }
        }));
        samplers.push(json!({
            "input": input,
            "output": output,
            "interpolation": if drive.step { "STEP" } else { "LINEAR" }
        }));
    }
    let mut anim = Map::new();
    if !name.is_empty() {
        anim.insert("name".into(), json!(name));
    }
    anim.insert("channels".into(), Value::Array(gl_channels));
    anim.insert("samplers".into(), Value::Array(samplers));
    push(w.json, "animations", Value::Object(anim));
    Ok(())
}

/// The avatar's own animations that play the face's weights must give a value for every target
/// the face now has (glTF: a weights output holds keys × targets values): their outputs are
/// written again with zeros for the `added` targets after the `old` ones (for `CUBICSPLINE`,
/// after each of a key's in-tangents, values and out-tangents). The old output accessors stay,
/// unused (a meshopt-compressed one keeps its bytes). A sampler that also drives a node of
/// another mesh is copied for the face's channels.
fn extend_weight_animations(
    avatar: &Avatar,
    w: &mut Writer,
    face: &FaceMesh,
    old: usize,
    added: usize,
) -> Result<()> {
    let jobs = face_weight_samplers(avatar, face);
    if jobs.is_empty() || old == 0 {
        return Ok(());
    }
    let outputs: Vec<usize> = jobs.iter().map(|j| j.output).collect();
    let values = crate::io::gltf::accessor_floats(&avatar.path, &outputs)?;
    for (job, values) in jobs.iter().zip(values) {
        let (a, s) = (job.animation, job.sampler);
        if values.len() % old != 0 {
            return Err(avatar.fail(format!(
                "animation {a} sampler {s}: {} weights are not a multiple of the face's {old} morph targets",
                values.len()
            )));
        }
        let mut extended = Vec::with_capacity(values.len() / old * (old + added));
        for block in values.chunks_exact(old) {
            extended.extend_from_slice(block);
            extended.extend(std::iter::repeat_n(0.0f32, added));
        }
        let accessor = w.scalars(&extended, false)?;
        let anim = &mut w.json["animations"][a];
        let sampler = if job.shared {
            copy_sampler_for_face(anim, s, face)
        } else {
            s
        };
        anim["samplers"][sampler]["output"] = json!(accessor);
    }
    Ok(())
}

/// An animation sampler that plays the face's weights.
struct FaceSampler {
    animation: usize,
    sampler: usize,
    /// Its output accessor.
    output: usize,
    /// Whether it also drives a channel that is not the face's weights.
    shared: bool,
}

/// Every sampler of the avatar's animations that plays the weights of a node showing the face,
/// once each.
fn face_weight_samplers(avatar: &Avatar, face: &FaceMesh) -> Vec<FaceSampler> {
    let mut jobs: Vec<FaceSampler> = Vec::new();
    for (a, anim) in array(&avatar.json, "animations").iter().enumerate() {
        let drives_face = |channel: &Value| drives_weights_of(channel, &face.nodes);
        for channel in array(anim, "channels").iter().filter(|c| drives_face(c)) {
            let Some(s) = channel.get("sampler").and_then(Value::as_u64) else {
                continue;
            };
            let s = s as usize;
            let Some(output) = anim["samplers"][s].get("output").and_then(Value::as_u64) else {
                continue;
            };
            let shared = array(anim, "channels").iter().any(|c| {
                c.get("sampler").and_then(Value::as_u64) == Some(s as u64) && !drives_face(c)
            });
            if !jobs.iter().any(|j| j.animation == a && j.sampler == s) {
                jobs.push(FaceSampler {
                    animation: a,
                    sampler: s,
                    output: output as usize,
                    shared,
                });
            }
        }
    }
    jobs
}

/// Copies sampler `s` of `anim` and points the face's channels that use it at the copy;
/// returns the copy's index.
fn copy_sampler_for_face(anim: &mut Value, s: usize, face: &FaceMesh) -> usize {
    let copy = anim["samplers"][s].clone();
    let new = push(anim, "samplers", copy);
    if let Some(Value::Array(channels)) = anim.get_mut("channels") {
        for c in channels.iter_mut() {
            let mine = drives_weights_of(c, &face.nodes);
            if mine && c.get("sampler").and_then(Value::as_u64) == Some(s as u64) {
                c["sampler"] = json!(new);
            }
        }
    }
    new
}

/// Whether an animation channel plays the morph weights of one of `nodes`.
fn drives_weights_of(channel: &Value, nodes: &[usize]) -> bool {
    let target = &channel["target"];
    let node = target.get("node").and_then(Value::as_u64);
    target.get("path").and_then(Value::as_str) == Some("weights")
        && node.is_some_and(|n| nodes.contains(&(n as usize)))
}
