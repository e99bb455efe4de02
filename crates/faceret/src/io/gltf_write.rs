//! glTF 2.0 binary (`.glb`) writer: a mesh, its morph targets and its animations in one file
//! that any glTF viewer plays.
//!
//! # Layout
//!
//! One scene with one node holding one mesh with one triangle primitive:
//!
//! * `POSITION` (with `min`/`max`), `NORMAL` (area-weighted smooth normals of the rest shape)
//!   and `u32` indices; every vertex keeps its index, so landmark indices stay valid;
//! * one morph target per [`Mesh::morph_targets`] entry (`POSITION` offsets, with the `min`/`max`
//!   the specification requires, and `NORMAL` offsets), named in `mesh.extras.targetNames`;
//!   `mesh.weights` is all zeros, so the file shows the rest shape when no animation plays;
//! * one glTF animation per [`Animation`], each a single `weights` channel on the node.
//!
//! # Animations
//!
//! * [`AnimationData::Weights`]: the curves are matched to the mesh's morph targets by name with
//!   [`crate::names::bind_curves`] (curves that match no target are dropped; an animation none of
//!   whose curves match is an error). Keys at `frame / fps` seconds, `LINEAR` interpolation, one
//!   weight per morph target of the file per key.
//! * [`AnimationData::Shapes`], the **exact** form: every frame becomes a morph target of its own
//!   (its offsets from the rest positions), named `frame{i}` (all of one animation's frames get the
//!   suffix `.1`, `.2`, ... when a name is already taken, by a mesh target or an earlier shapes
//!   animation). The animation is a
//!   `STEP` weights animation with one key per frame: at `i / fps` seconds the weight of
//!   `frame{i}` is 1 and every other weight is 0, so sampling the file at a frame's time gives
//!   that frame's vertex positions exactly as stored (up to the `f32` rounding of
//!   `rest + (frame - rest)`), with no morph-target fitting. The cost is one morph target per
//!   frame (`12 * vertices` bytes each) plus `frames * targets` weights.
//!
//! # Normals of the morph targets
//!
//! Clients add morph-target normal offsets linearly and renormalise (three.js, game engines);
//! without them a moving face is lit with its rest normals. By default
//! ([`TargetNormals::PerTarget`]) a target's `NORMAL` offset is the smooth normal of
//! `rest + target` minus the rest normal: exact for a target played alone at weight 1 (so exact
//! for every frame of the exact form), the usual linear approximation for mixes.
//! [`TargetNormals::Given`] takes them from the caller (the compact form fits them over many
//! poses, see [`crate::output::compact`]).
//!
//! Every morph target in the file (mesh targets first, then the frame targets of each shapes
//! animation in order) gets a weight in every animation: weights animations leave frame targets
//! at 0, shapes animations leave mesh targets at 0.
//!
//! Key times are `frame / fps` seconds rounded once to `f32`; a reader that samples at
//! `frame / fps` computed the same way (as [`crate::io::gltf::load_gltf`] does) lands exactly
//! on the keys, which matters for the `STEP` keys of the exact form.

use std::collections::HashSet;
use std::path::Path;

use serde_json::{json, Map, Value};

use crate::animation::{Animation, AnimationData};
use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// Context used in errors from [`glb_bytes`], which has no file name.
const CONTEXT: &str = "glTF output";

const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

const GLB_MAGIC: u32 = 0x4654_6C67; // "glTF"
const GLB_VERSION: u32 = 2;
const CHUNK_JSON: u32 = 0x4E4F_534A; // "JSON"
const CHUNK_BIN: u32 = 0x004E_4942; // "BIN\0"

/// How the `NORMAL` offsets of the mesh's own morph targets are made (frame targets of the
/// exact form always get the exact normal change of their frame).
#[derive(Debug, Clone, Copy, Default)]
pub enum TargetNormals<'a> {
    /// `normal(rest + target) - normal(rest)`, smooth area-weighted normals.
    #[default]
    PerTarget,
    /// One offset per vertex for each of the mesh's morph targets, in order.
    Given(&'a [Vec<[f32; 3]>]),
}

/// Writes `mesh` and `animations` to `path` as a binary glTF 2.0 file (see the module docs for
/// the layout), atomically: a reader never sees half a file, and on error the old file stays.
pub fn write_glb(path: &Path, mesh: &Mesh, animations: &[Animation]) -> Result<()> {
    write_glb_with(path, mesh, animations, TargetNormals::PerTarget)
}

/// [`write_glb`] with the morph targets' normal offsets chosen by `normals`.
pub fn write_glb_with(
    path: &Path,
    mesh: &Mesh,
    animations: &[Animation],
    normals: TargetNormals,
) -> Result<()> {
    let bytes = encode(mesh, animations, normals, &path.display().to_string())?;
    super::write_atomic(path, &bytes)
}

/// The bytes of the binary glTF 2.0 file [`write_glb`] writes.
pub fn glb_bytes(mesh: &Mesh, animations: &[Animation]) -> Result<Vec<u8>> {
    encode(mesh, animations, TargetNormals::PerTarget, CONTEXT)
}

/// The bytes of the file [`write_glb_with`] writes.
pub fn glb_bytes_with(
    mesh: &Mesh,
    animations: &[Animation],
    normals: TargetNormals,
) -> Result<Vec<u8>> {
    encode(mesh, animations, normals, CONTEXT)
}

/// One animation, checked and ready to encode.
struct Plan<'a> {
    /// Key times, one per frame.
    times: Vec<f32>,
    kind: PlanKind<'a>,
}

enum PlanKind<'a> {
    /// Per frame, one weight per morph target of the mesh (frame targets not included).
    Weights { rig_weights: Vec<f32> },
    /// Frames (`positions`, frame-major) stored as the morph targets
    /// `first_target .. first_target + frames`.
    Shapes {
        positions: &'a [[f32; 3]],
        first_target: usize,
    },
}

/// The bytes of the file: every input is checked and planned first, then encoded in file order.
fn encode(
    mesh: &Mesh,
    animations: &[Animation],
    normals: TargetNormals,
    context: &str,
) -> Result<Vec<u8>> {
    check_mesh(mesh, normals, context)?;
    let (plans, target_names) = plan_animations(mesh, animations, context)?;
    let target_count = target_names.len();

    let mut b = Builder::default();
    let position = b.vec3(&mesh.positions, true)?;
    let rest_normals = smooth_normals(mesh);
    let normal = b.vec3(&rest_normals, false)?;
    let indices = b.indices(&mesh.triangles)?;
    let mut targets = Vec::with_capacity(target_count);
    encode_mesh_targets(&mut b, mesh, normals, &rest_normals, &mut targets)?;
    encode_frame_targets(&mut b, mesh, &plans, &rest_normals, &mut targets)?;
    let mut gltf_animations = Vec::with_capacity(plans.len());
    for (anim, plan) in animations.iter().zip(&plans) {
        gltf_animations.push(encode_animation(&mut b, mesh, anim, plan, target_count)?);
    }
    let primitive = json!({ "POSITION": position, "NORMAL": normal });
    let gltf_mesh = mesh_json(primitive, indices, targets, target_names);
    let root = document_json(gltf_mesh, gltf_animations, &mut b);
    let json = serde_json::to_vec(&root)
        .map_err(|e| Error::invalid(context, format!("cannot encode the glTF JSON: {e}")))?;
    assemble(json, b.bin, context)
}

/// Checks the mesh and the caller's normal offsets before any animation is looked at.
fn check_mesh(mesh: &Mesh, normals: TargetNormals, context: &str) -> Result<()> {
    mesh.validate(context)?;
    if let TargetNormals::Given(given) = normals {
        check_given_normals(mesh, given, context)?;
    }
    let n = mesh.vertex_count();
    if n >= u32::MAX as usize {
        return Err(Error::invalid(
            context,
            format!("{n} vertices do not fit 32-bit indices"),
        ));
    }
    Ok(())
}

/// [`TargetNormals::Given`] must hold one finite offset per vertex for each mesh target.
fn check_given_normals(mesh: &Mesh, given: &[Vec<[f32; 3]>], context: &str) -> Result<()> {
    let n = mesh.vertex_count();
    if given.len() != mesh.morph_targets.len() || given.iter().any(|g| g.len() != n) {
        return Err(Error::invalid(
            context,
            format!(
                "{} normal offset lists for {} morph targets of {n} vertices",
                given.len(),
                mesh.morph_targets.len()
            ),
        ));
    }
    if given.iter().flatten().flatten().any(|c| !c.is_finite()) {
        return Err(Error::invalid(context, "a normal offset is not finite"));
    }
    Ok(())
}

/// Checks every animation and collects the morph targets of the file: the mesh's, then one per
/// frame of each shapes animation. Nothing is encoded before all input is known to be good.
fn plan_animations<'a>(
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

/// Appends the mesh's own morph targets, with their normal offsets chosen by `normals`.
fn encode_mesh_targets(
    b: &mut Builder,
    mesh: &Mesh,
    normals: TargetNormals,
    rest_normals: &[[f32; 3]],
    targets: &mut Vec<Value>,
) -> Result<()> {
    let mut shape = Vec::with_capacity(mesh.vertex_count());
    for (t, target) in mesh.morph_targets.iter().enumerate() {
        let accessor = b.vec3(&target.deltas, true)?;
        let normal_deltas = match normals {
            TargetNormals::Given(given) => b.vec3(&given[t], false)?,
            TargetNormals::PerTarget => {
                shape.clear();
                shape.extend(
                    mesh.positions
                        .iter()
                        .zip(&target.deltas)
                        .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]),
                );
                let moved = normal_offsets(&shape, &mesh.triangles, rest_normals);
                b.vec3(&moved, false)?
            }
        };
        targets.push(json!({ "POSITION": accessor, "NORMAL": normal_deltas }));
    }
    Ok(())
}

/// Appends one morph target per frame of each shapes animation (the exact form).
fn encode_frame_targets(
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

/// One glTF animation: a single `weights` channel on the node, its keys and weights encoded.
fn encode_animation(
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

/// The glTF mesh: one triangle primitive with `attributes`, and the morph targets (named in
/// `extras.targetNames`, default weights 0) when there are any.
fn mesh_json(
    attributes: Value,
    indices: usize,
    targets: Vec<Value>,
    target_names: Vec<String>,
) -> Value {
    let target_count = target_names.len();
    let mut primitive = Map::new();
    primitive.insert("attributes".into(), attributes);
    primitive.insert("indices".into(), json!(indices));
    primitive.insert("mode".into(), json!(4));
    let mut gltf_mesh = Map::new();
    gltf_mesh.insert("name".into(), json!("face"));
    if target_count > 0 {
        primitive.insert("targets".into(), Value::Array(targets));
        gltf_mesh.insert("weights".into(), json!(vec![0.0f32; target_count]));
        gltf_mesh.insert("extras".into(), json!({ "targetNames": target_names }));
    }
    gltf_mesh.insert("primitives".into(), json!([Value::Object(primitive)]));
    Value::Object(gltf_mesh)
}

/// The root JSON object: one scene, one node showing `gltf_mesh`, and the builder's accessors
/// and buffer views (taken out of `b`, whose binary chunk stays for [`assemble`]).
fn document_json(gltf_mesh: Value, gltf_animations: Vec<Value>, b: &mut Builder) -> Value {
    let bin_len = b.bin.len();
    let mut root = Map::new();
    root.insert(
        "asset".into(),
        json!({ "version": "2.0", "generator": "faceret" }),
    );
    root.insert("scene".into(), json!(0));
    root.insert("scenes".into(), json!([{ "nodes": [0] }]));
    root.insert("nodes".into(), json!([{ "name": "face", "mesh": 0 }]));
    root.insert("meshes".into(), json!([gltf_mesh]));
    if !gltf_animations.is_empty() {
        root.insert("animations".into(), Value::Array(gltf_animations));
    }
    root.insert(
        "accessors".into(),
        Value::Array(std::mem::take(&mut b.accessors)),
    );
    root.insert(
        "bufferViews".into(),
        Value::Array(std::mem::take(&mut b.buffer_views)),
    );
    root.insert("buffers".into(), json!([{ "byteLength": bin_len }]));
    Value::Object(root)
}

/// A frame's offsets from the rest positions.
fn frame_offsets<'a>(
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

/// The binary chunk with its buffer views and accessors, one view per accessor.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    buffer_views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    /// Appends 4-byte words as a new buffer view; returns its index.
    fn view(&mut self, words: impl Iterator<Item = [u8; 4]>, target: Option<u32>) -> Result<usize> {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend(words.flatten());
        let length = self.bin.len() - offset;
        if self.bin.len() > u32::MAX as usize {
            return Err(too_big());
        }
        let mut view = Map::new();
        view.insert("buffer".into(), json!(0));
        view.insert("byteOffset".into(), json!(offset));
        view.insert("byteLength".into(), json!(length));
        if let Some(target) = target {
            view.insert("target".into(), json!(target));
        }
        self.buffer_views.push(Value::Object(view));
        Ok(self.buffer_views.len() - 1)
    }

    fn accessor(&mut self, accessor: Value) -> usize {
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    /// A `VEC3` float vertex attribute, with `min`/`max` when `bounds`.
    fn vec3(&mut self, data: &[[f32; 3]], bounds: bool) -> Result<usize> {
        let view = self.view(
            data.iter().flatten().map(|c| c.to_le_bytes()),
            Some(ARRAY_BUFFER),
        )?;
        let mut accessor = json!({
            "bufferView": view,
            "componentType": FLOAT,
            "count": data.len(),
            "type": "VEC3",
        });
        if bounds {
            let mut min = [f32::INFINITY; 3];
            let mut max = [f32::NEG_INFINITY; 3];
            for p in data {
                for k in 0..3 {
                    min[k] = min[k].min(p[k]);
                    max[k] = max[k].max(p[k]);
                }
            }
            accessor["min"] = json!(min);
            accessor["max"] = json!(max);
        }
        Ok(self.accessor(accessor))
    }

    /// A `SCALAR` float accessor (animation data), with `min`/`max` when `bounds`.
    fn scalars(&mut self, data: &[f32], bounds: bool) -> Result<usize> {
        let view = self.view(data.iter().map(|c| c.to_le_bytes()), None)?;
        let mut accessor = json!({
            "bufferView": view,
            "componentType": FLOAT,
            "count": data.len(),
            "type": "SCALAR",
        });
        if bounds {
            let min = data.iter().copied().fold(f32::INFINITY, f32::min);
            let max = data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            accessor["min"] = json!([min]);
            accessor["max"] = json!([max]);
        }
        Ok(self.accessor(accessor))
    }

    /// Triangle indices as `u32`.
    fn indices(&mut self, triangles: &[[u32; 3]]) -> Result<usize> {
        let view = self.view(
            triangles.iter().flatten().map(|i| i.to_le_bytes()),
            Some(ELEMENT_ARRAY_BUFFER),
        )?;
        Ok(self.accessor(json!({
            "bufferView": view,
            "componentType": UNSIGNED_INT,
            "count": triangles.len() * 3,
            "type": "SCALAR",
        })))
    }
}

fn too_big() -> Error {
    Error::invalid(
        CONTEXT,
        "the data exceeds the 4 GiB a binary glTF file can hold",
    )
}

/// The GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk padded with
/// zeros, both to 4 bytes.
pub(crate) fn assemble(mut json: Vec<u8>, mut bin: Vec<u8>, context: &str) -> Result<Vec<u8>> {
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let total32 = u32::try_from(total).map_err(|_| {
        Error::invalid(
            context,
            format!("{total} bytes exceed the 4 GiB a binary glTF file can hold"),
        )
    })?;
    let mut out = Vec::with_capacity(total);
    for word in [GLB_MAGIC, GLB_VERSION, total32] {
        out.extend_from_slice(&word.to_le_bytes());
    }
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MorphTarget;

    fn quad() -> Mesh {
        Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            morph_targets: vec![MorphTarget {
                name: "jawOpen".into(),
                deltas: vec![[0.0, -0.5, 0.0]; 4],
            }],
            ..Mesh::default()
        }
    }

    #[test]
    fn glb_header_and_chunks_are_aligned() {
        let bytes = glb_bytes(&quad(), &[]).unwrap();
        assert_eq!(&bytes[0..4], b"glTF");
        assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 2);
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        assert_eq!(json_len % 4, 0);
        assert_eq!(&bytes[16..20], b"JSON");
        let bin_at = 20 + json_len;
        let bin_len = u32::from_le_bytes(bytes[bin_at..bin_at + 4].try_into().unwrap()) as usize;
        assert_eq!(bin_len % 4, 0);
        assert_eq!(&bytes[bin_at + 4..bin_at + 8], b"BIN\0");
        assert_eq!(bin_at + 8 + bin_len, bytes.len());
        let json: Value = serde_json::from_slice(&bytes[20..bin_at]).unwrap();
        assert_eq!(json["asset"]["generator"], "faceret");
        assert_eq!(json["meshes"][0]["extras"]["targetNames"][0], "jawOpen");
        assert_eq!(json["meshes"][0]["weights"], json!([0.0]));
    }

    #[test]
    fn normals_are_area_weighted_and_unit() {
        let mut m = quad();
        m.positions.push([5.0, 5.0, 5.0]); // unused vertex
        let n = smooth_normals(&m);
        for v in &n[..4] {
            assert_eq!(*v, [0.0, 0.0, 1.0]);
        }
        assert_eq!(n[4], [0.0, 0.0, 1.0]);
        // A bent pair: the big triangle dominates the shared vertices.
        let bent = Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [10.0, 0.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            triangles: vec![[0, 2, 1], [0, 1, 3]],
            ..Mesh::default()
        };
        let n = smooth_normals(&bent);
        assert!(n[0][2] > 0.99 && n[0][0] > 0.0, "{:?}", n[0]);
        for v in n {
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let m = quad();
        let anim = |fps: f32, data: AnimationData| Animation {
            name: "a".into(),
            fps,
            data,
        };
        let w = |values: Vec<f32>| AnimationData::Weights {
            names: vec!["jawOpen".into()],
            values,
        };
        for bad in [
            anim(0.0, w(vec![0.0])),
            anim(f32::NAN, w(vec![0.0])),
            anim(30.0, w(vec![])),
            anim(30.0, w(vec![f32::INFINITY])),
            anim(
                30.0,
                AnimationData::Weights {
                    names: vec!["Foo".into()],
                    values: vec![1.0],
                },
            ),
            anim(
                30.0,
                AnimationData::Shapes {
                    vertex_count: 3,
                    positions: vec![[0.0; 3]; 3],
                },
            ),
            anim(
                30.0,
                AnimationData::Shapes {
                    vertex_count: 4,
                    positions: vec![[0.0; 3]; 6],
                },
            ),
            anim(
                30.0,
                AnimationData::Shapes {
                    vertex_count: 4,
                    positions: vec![[f32::NAN; 3]; 4],
                },
            ),
        ] {
            let e = glb_bytes(&m, std::slice::from_ref(&bad));
            assert!(
                matches!(e, Err(Error::Invalid { .. } | Error::VertexCount { .. })),
                "{bad:?}: {e:?}"
            );
        }
        // Key times past f32 range; a frame whose offset from the rest shape overflows.
        let e = glb_bytes(&m, &[anim(1e-45, w(vec![0.0, 0.0]))]);
        assert!(matches!(e, Err(Error::Invalid { .. })), "{e:?}");
        let mut far = quad();
        far.positions[0][0] = -3e38;
        let mut frame = far.positions.clone();
        frame[0][0] = 3e38;
        let e = glb_bytes(
            &far,
            &[anim(
                30.0,
                AnimationData::Shapes {
                    vertex_count: 4,
                    positions: frame,
                },
            )],
        );
        assert!(matches!(e, Err(Error::Invalid { .. })), "{e:?}");

        let mut broken = quad();
        broken.triangles.push([0, 1, 9]);
        assert!(glb_bytes(&broken, &[]).is_err());
    }

    #[test]
    fn frame_target_names_stay_unique() {
        let mut m = quad();
        m.morph_targets[0].name = "frame0".into();
        let shapes = Animation {
            name: "s".into(),
            fps: 30.0,
            data: AnimationData::Shapes {
                vertex_count: 4,
                positions: vec![[0.0; 3]; 8],
            },
        };
        let bytes = glb_bytes(&m, &[shapes.clone(), shapes]).unwrap();
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let json: Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
        assert_eq!(
            json["meshes"][0]["extras"]["targetNames"],
            json!(["frame0", "frame0.1", "frame1.1", "frame0.2", "frame1.2"])
        );
    }
}
