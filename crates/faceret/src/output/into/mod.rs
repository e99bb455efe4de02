//! Into the user's own file: the whole avatar written back — every node, mesh, skin, material,
//! texture, animation and extension kept as it was, compressed buffers included — with the
//! retargeted animation added to its face mesh.
//!
//! # Finding the face
//!
//! The avatar is read by faceret's glTF reader ([`crate::io::gltf`]: meshopt and quantised
//! data decoded, every primitive placed by its node, a skinned one by its bind pose), so the
//! face is found in the same space, and with the same vertices, as `faceret-train fit` saw
//! when it trained on the file. The face is the mesh (all of its triangle primitives, in
//! order, as one node shows it) or the single primitive whose vertices are the bundle's target
//! character B, vertex for vertex: the same count and the same shape up to a similarity (a face
//! the bundle knows in centimetres sits in a metre avatar, turned, moved). The similarity is
//! fitted ([`Similarity::fit`](crate::output::similarity::Similarity::fit)) from B's rest shape to the placed positions and must leave no
//! vertex further than [`MAX_RELATIVE_RESIDUAL`] of the face's size. `part`
//! (`--part`) picks a mesh by mesh or node name, or one primitive as `mesh#index`.
//!
//! # What is added
//!
//! Motion found in B's space is carried into the placed space through the similarity (offsets
//! by `scale · rotation`, normal offsets by the rotation), then into each primitive's own data
//! space, where glTF applies morph targets (before the node transform and skinning): the
//! reader placed the primitive by a matrix `T` ([`crate::mesh::GltfSource::transform`]), so an
//! offset `d` is stored as `linear(T)⁻¹ · d` and a normal offset as `linear(T)ᵀ · n / ∛|det|`
//! (normals go by the inverse transpose; renormalised, the uniform part of the scale drops
//! out). Reading the output again gives exactly the placed motion. Either
//!
//! * [`IntoForm::Rig`]: weights for the face mesh's own morph targets (solved against them by
//!   [`crate::output::rig`]); every other mesh with morph targets of the same names (teeth,
//!   eyes; names compared by [`canonical_name`](crate::names::canonical_name)) gets the same weights; or
//! * [`IntoForm::Targets`]: new morph targets appended to every primitive of the face mesh
//!   (zero on primitives that are not B's), `FLOAT` accessors (allowed beside quantised
//!   positions by `KHR_mesh_quantization`), with `NORMAL` offsets where the primitive has
//!   normals, named in `extras.targetNames`, and their weights; the face's own targets stay at
//!   0 in this animation.
//!
//! The animation is one new glTF animation with a `weights` channel for each node that shows a
//! driven mesh. Nothing of the input is changed except what that needs: the targets' lists,
//! `mesh.weights` and `node.weights` (extended with zeros), and `extras.targetNames`.
//!
//! # The file
//!
//! The output is one binary glTF: all the input's buffers merged into its binary chunk (each
//! at a 16-byte boundary, buffer views shifted to match), images given by URI (files beside a
//! `.gltf`, data URIs, resolved by [`crate::io::uri`] as the reader resolves buffers: regular
//! files inside the glTF's folder only) embedded as buffer views, and the new data appended, uncompressed.
//! Meshopt-compressed buffer views keep their compressed bytes (their
//! `EXT_meshopt_compression` references shifted like the views); buffers that hold no data
//! (the meshopt fallback buffer) stay separate. Nothing is decoded and encoded again. The JSON
//! is carried as [`Value`](serde_json::Value)s, so extensions and extras faceret does not know survive untouched.
//!
//! # The parts
//!
//! `avatar` reads the file for rewriting, `face` finds the face in it, `weights` makes what
//! the animation plays (with `targets`, the new morph targets), `writer` merges the buffers
//! and writes the output; `gltf_json` is the JSON they share. None imports another above it:
//! `gltf_json` ← `avatar` ← `face`, `writer` ← `targets` ← `weights`.

mod avatar;
mod face;
mod gltf_json;
mod targets;
mod weights;
mod writer;

use std::path::Path;

pub use avatar::Avatar;
pub use face::{FaceMesh, PrimitiveSpan, MAX_RELATIVE_RESIDUAL};
use weights::{add_animation, animation_key_times, drive_new_targets, drive_rig};
use weights::{make_room_for_new_targets, NewTargets};
use writer::{encode_glb, merge_buffers, Writer};

use crate::error::{Error, Result};
use crate::mesh::MorphTarget;

/// What to add to the face.
#[derive(Debug, Clone, Copy)]
pub enum IntoForm<'a> {
    /// `frames × face targets` weights of the face mesh's own morph targets.
    Rig { weights: &'a [f32] },
    /// New morph targets in B's space with their normal offsets (B's space), and
    /// `frames × targets.len()` weights; `step` for `STEP` keys (the exact form).
    Targets {
        targets: &'a [MorphTarget],
        normal_offsets: &'a [Vec<[f32; 3]>],
        weights: &'a [f32],
        step: bool,
    },
}

/// The animation to add.
#[derive(Debug, Clone, Copy)]
pub struct IntoAnimation<'a> {
    pub name: &'a str,
    pub fps: f32,
    pub frames: usize,
    pub form: IntoForm<'a>,
}

/// What [`write_into`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct IntoReport {
    /// (mesh name, morph targets of it driven by the animation) for every driven mesh.
    pub driven: Vec<(String, usize)>,
    /// Morph targets added to the face mesh.
    pub added_targets: usize,
    pub bytes: usize,
}

/// Writes `avatar` with `animation` added to `face` (see the module docs) to `out`, a `.glb`,
/// atomically.
pub fn write_into(
    avatar: &Avatar,
    face: &FaceMesh,
    animation: &IntoAnimation,
    out: &Path,
) -> Result<IntoReport> {
    let (bytes, report) = into_bytes(avatar, face, animation)?;
    crate::io::write_atomic(out, &bytes)?;
    Ok(IntoReport {
        bytes: bytes.len(),
        ..report
    })
}

/// The bytes [`write_into`] writes.
pub fn into_bytes(
    avatar: &Avatar,
    face: &FaceMesh,
    animation: &IntoAnimation,
) -> Result<(Vec<u8>, IntoReport)> {
    let ctx = avatar.context();
    let frames = animation.frames;
    if frames == 0 || !(animation.fps.is_finite() && animation.fps > 0.0) {
        return Err(Error::invalid(
            &ctx,
            format!("{frames} frames at {} fps: nothing to add", animation.fps),
        ));
    }
    let mut json = avatar.json.clone();
    let mut bin = Vec::new();
    merge_buffers(avatar, &mut json, &mut bin)?;
    let mut w = Writer {
        json: &mut json,
        bin: &mut bin,
    };
    let drive = match animation.form {
        IntoForm::Rig { weights } => drive_rig(avatar, face, frames, weights, &ctx)?,
        IntoForm::Targets {
            targets,
            normal_offsets,
            weights,
            step,
        } => {
            let new = NewTargets {
                targets,
                normal_offsets,
                weights,
            };
            drive_new_targets(&mut w, face, frames, &new, step, &ctx)?
        }
    };
    if drive.channels.is_empty() {
        return Err(Error::invalid(
            &ctx,
            format!("no node shows the face mesh '{}'", face.name),
        ));
    }
    if drive.added_targets > 0 {
        make_room_for_new_targets(avatar, &mut w, face, drive.added_targets)?;
    }
    let times = animation_key_times(frames, animation.fps, &ctx)?;
    add_animation(&mut w, animation.name, &times, &drive)?;
    let bytes = encode_glb(&mut json, bin, &ctx)?;
    Ok((
        bytes,
        IntoReport {
            driven: drive.driven,
            added_targets: drive.added_targets,
            bytes: 0,
        },
    ))
}
