//! Finding the face in the avatar: the mesh, or the one primitive, whose vertices are the
//! bundle's target character B up to a similarity (see [the module docs](super)).

use nalgebra::Matrix3;
use serde_json::Value;

use super::avatar::Avatar;
use super::gltf_json::array;
use crate::error::{Error, Result};
use crate::io::region::{pieces, select_piece, Piece, Region};
use crate::mesh::{GltfSource, Mesh, MorphTarget};
use crate::output::similarity::{Similarity, SimilarityFit};

/// The largest relative residual of the similarity between B and the face: 0.1 % of the face's
/// size (0.2 mm on a 20 cm face). Quantisation rounds: `gltf-transform quantize` (16 bits on
/// the skinned data's grid) moves tests/fixtures/avatar.glb's face 0.03 %; another character
/// with the same vertex count, or the same mesh reordered, is off by whole percents.
pub const MAX_RELATIVE_RESIDUAL: f64 = 1e-3;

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

impl Avatar {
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

    pub(super) fn nodes_of(&self, mesh: usize) -> Vec<usize> {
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

/// Whether `--part` names a candidate: its label (`MESH` or `MESH#p`), or, for the whole
/// mesh, the name of the node that shows it.
fn names_candidate(part: &str, piece: &Piece, label: &str, chosen: &[usize]) -> bool {
    let whole = chosen.len() == piece.parts.len();
    label == part || (whole && piece.node.as_deref() == Some(part))
}
