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
//! fitted ([`Similarity::fit`]) from B's rest shape to the placed positions and must leave no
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
//!   eyes; names compared by [`canonical_name`]) gets the same weights; or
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
//! is carried as [`Value`]s, so extensions and extras faceret does not know survive untouched.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Map, Value};

use crate::error::{Error, Result};
use crate::files::{read_regular, MAX_FILE_BYTES};
use crate::io::region::{pieces, select_piece, Piece, Region};
use crate::io::uri::{read_uri, Wanted};
use crate::mesh::{GltfSource, Mesh, MorphTarget};
use crate::names::canonical_name;
use crate::output::similarity::{Similarity, SimilarityFit};

/// The largest relative residual of the similarity between B and the face: 0.1 % of the face's
/// size (0.2 mm on a 20 cm face). Quantisation rounds: `gltf-transform quantize` (16 bits on
/// the skinned data's grid) moves tests/fixtures/avatar.glb's face 0.03 %; another character
/// with the same vertex count, or the same mesh reordered, is off by whole percents.
pub const MAX_RELATIVE_RESIDUAL: f64 = 1e-3;

const FLOAT: u64 = 5126;
const ARRAY_BUFFER: u64 = 34962;
const GLB_MAGIC: u32 = 0x4654_6C67;
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// A glTF file read for rewriting: its JSON as written, the bytes of its buffers and external
/// images, and the file as faceret's reader places it.
#[derive(Debug, Clone)]
pub struct Avatar {
    pub path: PathBuf,
    json: Value,
    /// The bytes of each buffer (`None`: a buffer with no data, such as a meshopt fallback).
    buffers: Vec<Option<Vec<u8>>>,
    /// Images given by URI: their bytes and MIME type, to embed.
    images: Vec<Option<(Vec<u8>, String)>>,
    /// Files the avatar refers to (external buffers and images).
    files: Vec<PathBuf>,
    /// Every primitive of the scene as [`crate::io::gltf::load_gltf`] reads it.
    placed: Mesh,
}

/// One primitive of the face and where its vertices sit in B's vertex order.
#[derive(Debug, Clone, PartialEq)]
pub struct PrimitiveSpan {
    pub primitive: usize,
    /// B's vertices `first_vertex .. first_vertex + local_vertices.len()` are this
    /// primitive's vertices `local_vertices` (its own indices, ascending: those its triangles
    /// use).
    pub first_vertex: usize,
    pub local_vertices: Vec<u32>,
    /// The primitive's vertex count (its `POSITION` accessor's).
    pub vertex_count: usize,
    /// Whether the primitive has a `NORMAL` attribute (its targets may then carry normals).
    pub has_normals: bool,
    /// Placed offsets into the primitive's data space: `linear(T)⁻¹`.
    pub to_local: Matrix3<f64>,
    /// Placed normal offsets into its data space: `linear(T)ᵀ / ∛|det linear(T)|`.
    pub normal_to_local: Matrix3<f64>,
}

impl PrimitiveSpan {
    fn new(
        source: &GltfSource,
        first_vertex: usize,
        local_vertices: Vec<u32>,
        has_normals: bool,
    ) -> Option<PrimitiveSpan> {
        let m = &source.transform;
        let linear = Matrix3::new(
            m[0], m[4], m[8], //
            m[1], m[5], m[9], //
            m[2], m[6], m[10],
        )
        .cast::<f64>();
        let det = linear.determinant();
        if !(det.is_finite() && det.abs() > 1e-30) {
            return None;
        }
        Some(PrimitiveSpan {
            primitive: source.primitive,
            first_vertex,
            local_vertices,
            vertex_count: source.vertex_count,
            has_normals,
            to_local: linear.try_inverse()?,
            normal_to_local: linear.transpose() / det.abs().cbrt(),
        })
    }
}

/// The face mesh found in an avatar.
#[derive(Debug, Clone)]
pub struct FaceMesh {
    /// The glTF mesh, and its name as faceret shows it (`MESH#p` for one primitive).
    pub mesh: usize,
    pub name: String,
    /// The nodes that show the mesh (each gets a weights channel).
    pub nodes: Vec<usize>,
    /// The primitives that are B, in B's vertex order.
    pub spans: Vec<PrimitiveSpan>,
    /// Primitives in the mesh (all get the same morph targets).
    pub primitive_count: usize,
    /// The face as faceret's reader places it (node or bind-pose transform applied; the world
    /// positions glTF viewers show at rest), in B's vertex order, with the mesh's own morph
    /// targets in the file's order (placed the same way).
    pub placed: Mesh,
    /// B's rest shape → the placed face.
    pub fit: SimilarityFit,
}

impl FaceMesh {
    /// The face's own morph targets carried into B's space (for solving weights against them).
    pub fn targets_in_b_space(&self) -> Vec<MorphTarget> {
        let s = &self.fit.similarity;
        self.placed
            .morph_targets
            .iter()
            .map(|t| MorphTarget {
                name: t.name.clone(),
                deltas: t.deltas.iter().map(|&d| s.offset_back(d)).collect(),
            })
            .collect()
    }
}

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

impl Avatar {
    /// Reads a `.glb` or `.gltf` (with its buffer and image files). The file is first read by
    /// [`crate::io::gltf::load_gltf`], so a malformed one gets the same error as anywhere else,
    /// and the face is found in what that reader makes of it.
    pub fn load(path: &Path) -> Result<Avatar> {
        let placed = crate::io::gltf::load_gltf(path, crate::io::DEFAULT_FPS)?
            .mesh
            .ok_or_else(|| Error::format(path, "the file holds no mesh"))?;
        let bytes = read_regular(path, MAX_FILE_BYTES)?;
        let (json, blob) = split_container(&bytes).map_err(|m| Error::format(path, m))?;
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let mut files = Vec::new();
        let mut buffers = Vec::new();
        for (i, b) in array(&json, "buffers").iter().enumerate() {
            let data = match b.get("uri").and_then(Value::as_str) {
                Some(uri) => {
                    // the reader above took this buffer: it is at least byteLength long
                    let length = b.get("byteLength").and_then(Value::as_u64).unwrap_or(0);
                    let wanted = Wanted::Exactly(usize::try_from(length).unwrap_or(usize::MAX));
                    let read = read_uri(uri, &dir, wanted)
                        .map_err(|m| Error::format(path, format!("buffer {i}: {m}")))?;
                    files.extend(read.file);
                    Some(read.bytes)
                }
                None if i == 0 && blob.is_some() => blob.clone(),
                None => None,
            };
            buffers.push(data);
        }
        let mut images = Vec::new();
        for (i, img) in array(&json, "images").iter().enumerate() {
            let embedded = match img.get("uri").and_then(Value::as_str) {
                Some(uri) => {
                    let read = read_uri(uri, &dir, Wanted::AtMost(MAX_FILE_BYTES))
                        .map_err(|m| Error::format(path, format!("image {i}: {m}")))?;
                    files.extend(read.file);
                    let data = read.bytes;
                    let mime = img
                        .get("mimeType")
                        .and_then(Value::as_str)
                        .map(str::to_string)
                        .or_else(|| data_uri_mime(uri))
                        .unwrap_or_else(|| mime_from_bytes(&data, uri));
                    Some((data, mime))
                }
                None => None,
            };
            images.push(embedded);
        }
        Ok(Avatar {
            path: path.to_path_buf(),
            json,
            buffers,
            images,
            files,
            placed,
        })
    }

    /// The external files the avatar refers to (its buffers and images), which a run reads.
    pub fn referenced_files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The glTF JSON as read.
    pub fn json(&self) -> &Value {
        &self.json
    }

    /// The whole file as faceret's reader places it.
    pub fn placed(&self) -> &Mesh {
        &self.placed
    }

    fn context(&self) -> String {
        self.path.display().to_string()
    }

    fn fail(&self, message: impl Into<String>) -> Error {
        Error::format(&self.path, message)
    }

    fn source(&self, part: usize) -> Option<&GltfSource> {
        self.placed.parts.get(part).and_then(|p| p.gltf.as_ref())
    }

    /// The mesh (or one primitive) that is B: see the module docs.
    pub fn find_face(&self, b_rest: &[[f32; 3]], part: Option<&str>) -> Result<FaceMesh> {
        let n = b_rest.len();
        let mut seen: Vec<String> = Vec::new();
        let mut matches = Vec::new();
        let mut named = false;
        for piece in pieces(&self.placed) {
            for (label, chosen) in self.candidates(&piece) {
                let one = Piece {
                    parts: chosen.clone(),
                    ..piece.clone()
                };
                let region = select_piece(&self.placed, &one)?;
                let count = region.to_full.len();
                // every candidate is listed, also those --part does not name: they are what
                // the user may pick instead
                let shown = format!("{label} ({count} vertices)");
                if !seen.contains(&shown) {
                    seen.push(shown);
                }
                if let Some(part) = part {
                    if !names_candidate(part, &piece, &label, &chosen) {
                        continue;
                    }
                    named = true;
                }
                if count != n || count == 0 {
                    continue;
                }
                let face = self.face_of(&label, &chosen, &region, b_rest)?;
                matches.push((label, face));
            }
        }
        if let (Some(part), false) = (part, named) {
            return Err(self.fail(format!(
                "--part '{part}' names no mesh or node of it (it has: {})",
                if seen.is_empty() {
                    "no triangle meshes".into()
                } else {
                    seen.join(", ")
                }
            )));
        }
        self.pick_face(&matches, &seen, n, part)
    }

    /// What of `piece` could be the face: the whole mesh, and each primitive of a mesh with
    /// several (labelled `MESH#p`), as (label, the reader's parts).
    fn candidates(&self, piece: &Piece) -> Vec<(String, Vec<usize>)> {
        let mut candidates = vec![(piece.name.clone(), piece.parts.clone())];
        if piece.parts.len() > 1 {
            for &p in &piece.parts {
                if let Some(s) = self.source(p) {
                    candidates.push((format!("{}#{}", piece.name, s.primitive), vec![p]));
                }
            }
        }
        candidates
    }

    /// The one match B fits closely enough, or an error saying why there is none or which
    /// several there are (`seen`: every candidate with its vertex count, for the message).
    fn pick_face(
        &self,
        matches: &[(String, FaceMesh)],
        seen: &[String],
        n: usize,
        part: Option<&str>,
    ) -> Result<FaceMesh> {
        let fitting: Vec<&(String, FaceMesh)> = matches
            .iter()
            .filter(|(_, f)| f.fit.relative_residual() <= MAX_RELATIVE_RESIDUAL)
            .collect();
        match fitting.as_slice() {
            [(_, face)] => Ok(face.clone()),
            [] => Err(self.no_fitting_face(matches.first(), seen, n, part)),
            many => {
                let first_mesh = many[0].1.mesh;
                if many.iter().all(|(_, f)| f.mesh == first_mesh) {
                    // A one-primitive match inside its own mesh, or one mesh shown by several
                    // nodes: the whole mesh as the first node shows it is listed first.
                    return Ok(many[0].1.clone());
                }
                let names: Vec<&str> = many.iter().map(|(l, _)| l.as_str()).collect();
                Err(self.fail(format!(
                    "several meshes are the bundle's target character ({}): choose one with \
                     --part",
                    names.join(", ")
                )))
            }
        }
    }

    /// Why no candidate is the face: the first with B's vertex count has another shape, or
    /// none has B's vertex count.
    fn no_fitting_face(
        &self,
        first_match: Option<&(String, FaceMesh)>,
        seen: &[String],
        n: usize,
        part: Option<&str>,
    ) -> Error {
        if let Some((label, face)) = first_match {
            return self.fail(format!(
                "'{label}' has the bundle's {n} target vertices but not its shape (after the \
                 best scale, rotation and translation a vertex is {:.3}% of the face's size \
                 away): it is not the character the bundle was trained on, or its vertices are \
                 in another order (glTF-Transform's meshopt reorders them: fit the bundle on the \
                 file you animate)",
                100.0 * face.fit.relative_residual()
            ));
        }
        self.fail(format!(
            "no mesh {}has the bundle's target character's {n} vertices (it has: {}); pass \
             --part MESH, or use the avatar the bundle was trained on",
            part.map(|p| format!("named '{p}' ")).unwrap_or_default(),
            if seen.is_empty() {
                "no triangle meshes".into()
            } else {
                seen.join(", ")
            }
        ))
    }

    fn nodes_of(&self, mesh: usize) -> Vec<usize> {
        array(&self.json, "nodes")
            .iter()
            .enumerate()
            .filter(|(_, n)| n.get("mesh").and_then(Value::as_u64) == Some(mesh as u64))
            .map(|(i, _)| i)
            .collect()
    }

    /// The face made of the reader's parts `chosen` (primitives of one mesh as one node shows
    /// it; `region` their vertices), with B fitted to it.
    fn face_of(
        &self,
        label: &str,
        chosen: &[usize],
        region: &Region,
        b_rest: &[[f32; 3]],
    ) -> Result<FaceMesh> {
        let sources: Vec<&GltfSource> = chosen.iter().filter_map(|&p| self.source(p)).collect();
        let Some(first) = sources.first() else {
            return Err(self.fail(format!("'{label}' is not a glTF mesh")));
        };
        let m = first.mesh;
        let prims = array(&self.json["meshes"][m], "primitives");
        let spans = self.spans_of(label, &sources, region, prims)?;
        // The mesh's own targets, in the file's order (the reader merged them by name).
        let morph_targets = first
            .targets
            .iter()
            .filter_map(|&t| region.mesh.morph_targets.get(t).cloned())
            .collect();
        let placed = Mesh {
            positions: region.mesh.positions.clone(),
            triangles: region.mesh.triangles.clone(),
            parts: Vec::new(),
            morph_targets,
        };
        placed.validate(&format!("{}: mesh '{label}'", self.context()))?;
        let fit = Similarity::fit(b_rest, &placed.positions).ok_or_else(|| {
            self.fail(format!(
                "mesh '{label}': the bundle's target character has no extent to fit"
            ))
        })?;
        Ok(FaceMesh {
            mesh: m,
            name: first.mesh_label(),
            nodes: self.nodes_of(m),
            spans,
            primitive_count: prims.len(),
            placed,
            fit,
        })
    }

    /// Where each primitive's vertices sit in `region` (B's vertex order), with the maps of
    /// offsets into its data space.
    fn spans_of(
        &self,
        label: &str,
        sources: &[&GltfSource],
        region: &Region,
        prims: &[Value],
    ) -> Result<Vec<PrimitiveSpan>> {
        let mut spans = Vec::new();
        for s in sources {
            let (lo, hi) = (s.first_vertex, s.first_vertex + s.vertex_count);
            let from = region.to_full.partition_point(|&v| (v as usize) < lo);
            let to = region.to_full.partition_point(|&v| (v as usize) < hi);
            let local = region.to_full[from..to]
                .iter()
                .map(|&v| v - lo as u32)
                .collect();
            let has_normals = prims
                .get(s.primitive)
                .is_some_and(|p| p["attributes"].get("NORMAL").is_some());
            let span = PrimitiveSpan::new(s, from, local, has_normals).ok_or_else(|| {
                self.fail(format!(
                    "'{label}' primitive {}: its node transform is singular, so offsets cannot \
                     be carried into its data",
                    s.primitive
                ))
            })?;
            spans.push(span);
        }
        Ok(spans)
    }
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
    let times = animation_key_times(animation, &ctx)?;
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

/// What the new animation plays, before it is encoded.
struct Drive {
    /// (node, frames × the mesh's targets) for each weights channel.
    channels: Vec<(usize, Vec<f32>)>,
    /// (mesh name, morph targets of it driven) for the report.
    driven: Vec<(String, usize)>,
    /// Morph targets appended to the face mesh.
    added_targets: usize,
    /// `STEP` keys rather than `LINEAR`.
    step: bool,
}

/// The parts of [`IntoForm::Targets`] that describe the new morph targets.
struct NewTargets<'a> {
    targets: &'a [MorphTarget],
    normal_offsets: &'a [Vec<[f32; 3]>],
    weights: &'a [f32],
}

/// [`IntoForm::Rig`]: the face's own targets get `weights`, and every other mesh with targets
/// of the same names follows.
fn drive_rig(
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
fn drive_new_targets(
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
fn make_room_for_new_targets(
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

/// Key times `frame / fps` rounded once to `f32`; they must increase and stay finite.
fn animation_key_times(animation: &IntoAnimation, ctx: &str) -> Result<Vec<f32>> {
    let frames = animation.frames;
    let times: Vec<f32> = (0..frames)
        .map(|f| (f as f64 / f64::from(animation.fps)) as f32)
        .collect();
    if times.windows(2).any(|p| p[1] <= p[0]) || times.iter().any(|t| !t.is_finite()) {
        return Err(Error::invalid(
            ctx,
            format!(
                "{frames} frames at {} fps do not give increasing key times",
                animation.fps
            ),
        ));
    }
    Ok(times)
}

/// Appends the new glTF animation: one sampler and `weights` channel per driven node, all on
/// the same key times.
fn add_animation(w: &mut Writer, name: &str, times: &[f32], drive: &Drive) -> Result<()> {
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

/// The `.glb` of `json` and its binary chunk `bin` (buffer 0, whose length is set here).
fn encode_glb(json: &mut Value, bin: Vec<u8>, ctx: &str) -> Result<Vec<u8>> {
    let bin_len = bin.len();
    if let Some(Value::Object(b0)) = json.get_mut("buffers").and_then(|b| b.get_mut(0)) {
        b0.insert("byteLength".into(), json!(bin_len));
    }
    let text = serde_json::to_vec(json)
        .map_err(|e| Error::invalid(ctx, format!("cannot encode the glTF JSON: {e}")))?;
    crate::io::gltf_write::assemble(text, bin, ctx)
}

/// Appends `targets` (B space) to every primitive of the face mesh, in each primitive's own
/// data space (see the module docs).
fn add_targets(
    w: &mut Writer,
    face: &FaceMesh,
    targets: &[MorphTarget],
    normal_offsets: &[Vec<[f32; 3]>],
) -> Result<()> {
    let m = face.mesh;
    for p in 0..face.primitive_count {
        let new = primitive_targets(w, face, p, targets, normal_offsets)?;
        let prim = &mut w.json["meshes"][m]["primitives"][p];
        match prim.get_mut("targets") {
            Some(Value::Array(list)) => list.extend(new),
            _ => {
                prim["targets"] = Value::Array(new);
            }
        }
    }
    let names = new_target_names(face, targets);
    name_targets(&mut w.json["meshes"][m], names, face, targets.len());
    Ok(())
}

/// The new targets of primitive `p`: carried into its data space where the primitive is part
/// of B, zero accessors where it is not.
fn primitive_targets(
    w: &mut Writer,
    face: &FaceMesh,
    p: usize,
    targets: &[MorphTarget],
    normal_offsets: &[Vec<[f32; 3]>],
) -> Result<Vec<Value>> {
    let span = face.spans.iter().find(|sp| sp.primitive == p);
    let prim = &w.json["meshes"][face.mesh]["primitives"][p];
    let has_normals = prim["attributes"].get("NORMAL").is_some();
    let count = prim["attributes"]
        .get("POSITION")
        .and_then(Value::as_u64)
        .and_then(|a| w.json["accessors"].get(a as usize))
        .and_then(|a| a.get("count"))
        .and_then(Value::as_u64)
        .unwrap_or(0) as usize;
    let mut new = Vec::with_capacity(targets.len());
    for (t, target) in targets.iter().enumerate() {
        let entry = match span {
            Some(sp) => {
                let s = &face.fit.similarity;
                let normals = has_normals.then(|| normal_offsets[t].as_slice());
                span_target(w, s, sp, &target.deltas, normals)?
            }
            None => {
                let mut entry = Map::new();
                entry.insert("POSITION".into(), json!(w.zeros(count, true)));
                if has_normals {
                    entry.insert("NORMAL".into(), json!(w.zeros(count, false)));
                }
                entry
            }
        };
        new.push(Value::Object(entry));
    }
    Ok(new)
}

/// One new target of a primitive that is part of B: B's offsets (and normal offsets, when the
/// primitive has normals) carried by the similarity and into the primitive's data space.
fn span_target(
    w: &mut Writer,
    s: &Similarity,
    sp: &PrimitiveSpan,
    deltas: &[[f32; 3]],
    normal_offsets: Option<&[[f32; 3]]>,
) -> Result<Map<String, Value>> {
    let mut d = vec![[0.0f32; 3]; sp.vertex_count];
    let mut n = vec![
        [0.0f32; 3];
        if normal_offsets.is_some() {
            sp.vertex_count
        } else {
            0
        }
    ];
    for (j, &local) in sp.local_vertices.iter().enumerate() {
        let b = sp.first_vertex + j;
        d[local as usize] = apply(&sp.to_local, s.offset(deltas[b]));
        if let Some(normals) = normal_offsets {
            let placed = s.normal_offset(normals[b]);
            n[local as usize] = apply(&sp.normal_to_local, placed);
        }
    }
    let mut entry = Map::new();
    entry.insert("POSITION".into(), json!(w.vec3(&d, true)?));
    if normal_offsets.is_some() {
        entry.insert("NORMAL".into(), json!(w.vec3(&n, false)?));
    }
    Ok(entry)
}

/// The face's target names followed by the new targets' names, each new one given the first
/// suffix `.1`, `.2`, ... that makes it unique.
fn new_target_names(face: &FaceMesh, targets: &[MorphTarget]) -> Vec<String> {
    let mut names: Vec<String> = face
        .placed
        .morph_targets
        .iter()
        .map(|t| t.name.clone())
        .collect();
    let mut taken: std::collections::HashSet<String> = names.iter().cloned().collect();
    for t in targets {
        let mut name = t.name.clone();
        let mut k = 1;
        while taken.contains(&name) {
            name = format!("{}.{k}", t.name);
            k += 1;
        }
        taken.insert(name.clone());
        names.push(name);
    }
    names
}

/// Gives the face mesh's JSON default weights for its `added` new targets and `names` in
/// `extras.targetNames`.
fn name_targets(mesh: &mut Value, names: Vec<String>, face: &FaceMesh, added: usize) {
    let existing = face.placed.morph_targets.len();
    let mut defaults: Vec<Value> = match mesh.get("weights") {
        Some(Value::Array(a)) => a.clone(),
        _ => vec![json!(0.0); existing],
    };
    defaults.extend(std::iter::repeat_n(json!(0.0), added));
    mesh["weights"] = Value::Array(defaults);
    match mesh.get_mut("extras") {
        None | Some(Value::Null) => mesh["extras"] = json!({ "targetNames": names }),
        Some(Value::Object(extras)) => {
            extras.insert("targetNames".into(), json!(names));
        }
        Some(_) => {} // extras of another kind: left as they are (targets stay unnamed)
    }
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

/// Whether `--part` names a candidate: its label (`MESH` or `MESH#p`), or, for the whole
/// mesh, the name of the node that shows it.
fn names_candidate(part: &str, piece: &Piece, label: &str, chosen: &[usize]) -> bool {
    let whole = chosen.len() == piece.parts.len();
    label == part || (whole && piece.node.as_deref() == Some(part))
}

/// Whether an animation channel plays the morph weights of one of `nodes`.
fn drives_weights_of(channel: &Value, nodes: &[usize]) -> bool {
    let target = &channel["target"];
    let node = target.get("node").and_then(Value::as_u64);
    target.get("path").and_then(Value::as_str) == Some("weights")
        && node.is_some_and(|n| nodes.contains(&(n as usize)))
}

/// `m · d` in f32.
fn apply(m: &Matrix3<f64>, d: [f32; 3]) -> [f32; 3] {
    let q = m * Vector3::new(f64::from(d[0]), f64::from(d[1]), f64::from(d[2]));
    [q.x as f32, q.y as f32, q.z as f32]
}

/// Appends binary data and accessors to the rewritten file.
struct Writer<'a> {
    json: &'a mut Value,
    bin: &'a mut Vec<u8>,
}

impl Writer<'_> {
    fn view(&mut self, bytes: impl Iterator<Item = u8>, target: Option<u64>) -> Result<usize> {
        align(self.bin, 16);
        let offset = self.bin.len();
        self.bin.extend(bytes);
        if self.bin.len() > u32::MAX as usize {
            return Err(Error::invalid("glTF output", "the file would exceed 4 GiB"));
        }
        let mut v =
            json!({ "buffer": 0, "byteOffset": offset, "byteLength": self.bin.len() - offset });
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        Ok(push(self.json, "bufferViews", v))
    }

    fn vec3(&mut self, data: &[[f32; 3]], bounds: bool) -> Result<usize> {
        let view = self.view(
            data.iter().flatten().flat_map(|c| c.to_le_bytes()),
            Some(ARRAY_BUFFER),
        )?;
        let mut a = json!({ "bufferView": view, "componentType": FLOAT, "count": data.len(), "type": "VEC3" });
        if bounds {
            let (lo, hi) = bounds3(data);
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        Ok(push(self.json, "accessors", a))
    }

    /// A VEC3 accessor of zeros with no buffer view (the spec's zero initialisation).
    fn zeros(&mut self, count: usize, bounds: bool) -> usize {
        let mut a = json!({ "componentType": FLOAT, "count": count.max(1), "type": "VEC3" });
        if bounds {
            a["min"] = json!([0.0, 0.0, 0.0]);
            a["max"] = json!([0.0, 0.0, 0.0]);
        }
        push(self.json, "accessors", a)
    }

    fn scalars(&mut self, data: &[f32], bounds: bool) -> Result<usize> {
        let view = self.view(data.iter().flat_map(|c| c.to_le_bytes()), None)?;
        let mut a = json!({ "bufferView": view, "componentType": FLOAT, "count": data.len(), "type": "SCALAR" });
        if bounds {
            let lo = data.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            a["min"] = json!([lo]);
            a["max"] = json!([hi]);
        }
        Ok(push(self.json, "accessors", a))
    }
}

/// Puts every buffer with data into `bin` (buffer 0 of the output) and images given by URI
/// into buffer views; buffers without data move behind it.
fn merge_buffers(avatar: &Avatar, json: &mut Value, bin: &mut Vec<u8>) -> Result<()> {
    let map = concat_buffers(avatar, json, bin);
    if let Some(Value::Array(views)) = json.get_mut("bufferViews") {
        for view in views.iter_mut() {
            remap_view(view, &map);
            if let Some(ext) = view
                .get_mut("extensions")
                .and_then(|e| e.get_mut("EXT_meshopt_compression"))
            {
                remap_view(ext, &map);
            }
        }
    }
    embed_images(avatar, json, bin);
    if bin.len() > u32::MAX as usize {
        return Err(Error::invalid(
            avatar.context(),
            "the merged buffers exceed 4 GiB",
        ));
    }
    Ok(())
}

/// Appends each buffer with data to `bin` (at a 16-byte boundary) and writes the output's
/// `buffers`: the merged one (the first such buffer's entry, without its URI), then those
/// without data. Returns, per old buffer, its new index and byte shift.
fn concat_buffers(avatar: &Avatar, json: &mut Value, bin: &mut Vec<u8>) -> Vec<(usize, usize)> {
    let old = array(&avatar.json, "buffers");
    let mut map = Vec::with_capacity(old.len());
    let mut kept: Vec<Value> = Vec::new();
    let mut first: Option<Value> = None;
    for (i, b) in old.iter().enumerate() {
        match &avatar.buffers[i] {
            Some(data) => {
                align(bin, 16);
                map.push((0usize, bin.len()));
                bin.extend_from_slice(data);
                if first.is_none() {
                    first = Some(b.clone());
                }
            }
            None => {
                kept.push(b.clone());
                map.push((kept.len(), 0));
            }
        }
    }
    let mut merged = match first {
        Some(Value::Object(o)) => o,
        _ => Map::new(),
    };
    merged.remove("uri");
    let mut buffers = vec![Value::Object(merged)];
    buffers.extend(kept);
    json["buffers"] = Value::Array(buffers);
    map
}

/// Points a buffer view (or its meshopt extension) at its buffer's new index and shift.
fn remap_view(view: &mut Value, map: &[(usize, usize)]) {
    let index = view.get("buffer").and_then(Value::as_u64).unwrap_or(0) as usize;
    if let Some(&(new, shift)) = map.get(index) {
        let offset = view.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize;
        view["buffer"] = json!(new);
        if shift > 0 || view.get("byteOffset").is_some() {
            view["byteOffset"] = json!(offset + shift);
        }
    }
}

/// Moves images given by URI into buffer views of `bin`, with their MIME types.
fn embed_images(avatar: &Avatar, json: &mut Value, bin: &mut Vec<u8>) {
    for (i, embedded) in avatar.images.iter().enumerate() {
        let Some((data, mime)) = embedded else {
            continue;
        };
        align(bin, 16);
        let offset = bin.len();
        bin.extend_from_slice(data);
        let view = push(
            json,
            "bufferViews",
            json!({ "buffer": 0, "byteOffset": offset, "byteLength": data.len() }),
        );
        let image = &mut json["images"][i];
        if let Value::Object(o) = image {
            o.remove("uri");
            o.insert("bufferView".into(), json!(view));
            o.insert("mimeType".into(), json!(mime));
        }
    }
}

/// Appends `value` to the array `key` of `json` (created when missing); returns its index.
fn push(json: &mut Value, key: &str, value: Value) -> usize {
    if !json.get(key).is_some_and(Value::is_array) {
        json[key] = json!([]);
    }
    let list = json[key].as_array_mut().expect("just made an array");
    list.push(value);
    list.len() - 1
}

fn array<'v>(json: &'v Value, key: &str) -> &'v [Value] {
    json.get(key)
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or(&[])
}

fn align(bin: &mut Vec<u8>, to: usize) {
    while bin.len() % to != 0 {
        bin.push(0);
    }
}

fn bounds3(data: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in data {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if data.is_empty() {
        ([0.0; 3], [0.0; 3])
    } else {
        (lo, hi)
    }
}

fn mesh_name(mesh: &Value, index: usize) -> String {
    mesh.get("name")
        .and_then(Value::as_str)
        .map(str::to_string)
        .unwrap_or_else(|| format!("mesh{index}"))
}

/// A mesh's morph target names (`extras.targetNames`, else `target{i}`, made unique as
/// [`crate::io::gltf`] does).
fn target_names(mesh: &Value, prims: &[Value]) -> Vec<String> {
    let count = prims
        .iter()
        .map(|p| array(p, "targets").len())
        .max()
        .unwrap_or(0);
    let given = mesh
        .get("extras")
        .and_then(|e| e.get("targetNames"))
        .and_then(Value::as_array);
    let mut names: Vec<String> = Vec::with_capacity(count);
    for i in 0..count {
        let name = given
            .and_then(|g| g.get(i))
            .and_then(Value::as_str)
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .unwrap_or_else(|| format!("target{i}"));
        let name = if names.contains(&name) {
            format!("{name}#{i}")
        } else {
            name
        };
        names.push(name);
    }
    names
}

/// The JSON and binary chunk of a `.glb`, or the JSON of a `.gltf`.
fn split_container(bytes: &[u8]) -> std::result::Result<(Value, Option<Vec<u8>>), String> {
    let word = |at: usize| {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    if word(0) != Some(GLB_MAGIC) {
        let json = serde_json::from_slice(bytes).map_err(|e| format!("not glTF JSON: {e}"))?;
        return Ok((json, None));
    }
    let mut at = 12;
    let mut json = None;
    let mut blob = None;
    while let (Some(len), Some(kind)) = (word(at), word(at + 4)) {
        let start = at + 8;
        let end = start
            .checked_add(len as usize)
            .filter(|&e| e <= bytes.len())
            .ok_or("a GLB chunk runs past the end of the file")?;
        match kind {
            CHUNK_JSON if json.is_none() => {
                json = Some(
                    serde_json::from_slice(&bytes[start..end])
                        .map_err(|e| format!("the JSON chunk is not JSON: {e}"))?,
                )
            }
            CHUNK_BIN if blob.is_none() => blob = Some(bytes[start..end].to_vec()),
            _ => {}
        }
        at = end;
    }
    Ok((json.ok_or("the GLB has no JSON chunk")?, blob))
}

fn data_uri_mime(uri: &str) -> Option<String> {
    let rest = uri.strip_prefix("data:")?;
    let mime = rest.split([';', ',']).next()?;
    (!mime.is_empty() && mime.starts_with("image/")).then(|| mime.to_string())
}

fn mime_from_bytes(data: &[u8], uri: &str) -> String {
    if data.starts_with(b"\x89PNG") {
        "image/png".into()
    } else if data.starts_with(&[0xFF, 0xD8]) {
        "image/jpeg".into()
    } else if data.len() > 12 && &data[8..12] == b"WEBP" {
        "image/webp".into()
    } else if data.starts_with(b"\xABKTX 20") {
        "image/ktx2".into()
    } else if uri.to_ascii_lowercase().ends_with(".png") {
        "image/png".into()
    } else {
        "image/jpeg".into()
    }
}
