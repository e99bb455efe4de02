//! The in-memory mesh every loader produces and every later stage consumes.

use crate::error::{Error, Result};

/// A named slice of a mesh's triangles: an OBJ object/group/material run or a glTF primitive.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// OBJ: `object/group` (either may be empty); glTF: the mesh name and primitive index.
    pub name: String,
    /// The material bound to these triangles, if any.
    pub material: Option<String>,
    /// The triangles `first_triangle .. first_triangle + triangle_count` belong to this part.
    pub first_triangle: usize,
    pub triangle_count: usize,
    /// Where a glTF primitive came from in its file (`None` for OBJ parts).
    pub gltf: Option<GltfSource>,
}

/// The glTF node, mesh and primitive a [`Part`] was read from, and how its data was placed, so
/// that results (retargeted positions, new morph targets) can be written back into that file.
///
/// The reader puts every primitive into one space: `positions = transform · POSITION` and
/// `deltas = linear(transform) · target POSITION`. To write a world-space offset `d` back into
/// the primitive's own morph target, store `linear(transform)⁻¹ · d` and leave the node, its
/// parents and the skin as they are; reading the file again then gives the same positions.
#[derive(Debug, Clone, PartialEq)]
pub struct GltfSource {
    /// Index (and name, if any) of the scene node that instances the mesh.
    pub node: usize,
    pub node_name: Option<String>,
    /// Index (and name, if any) of the glTF mesh, and the primitive's index in it.
    pub mesh: usize,
    pub mesh_name: Option<String>,
    pub primitive: usize,
    /// The node's skin, when the mesh is skinned.
    pub skin: Option<usize>,
    /// The primitive's vertices are `first_vertex .. first_vertex + vertex_count` of the mesh
    /// the file was read into (indices of the whole file, also in a [`crate::io::region::Region`]).
    pub first_vertex: usize,
    pub vertex_count: usize,
    /// The 4×4 matrix, column-major as glTF writes it, that took the primitive's data into the
    /// mesh: the node's world transform; for a skinned mesh, the bind-pose transform of the joint
    /// that carries most of the primitive's weight (joint world × inverse bind matrix), which
    /// is where glTF viewers draw the mesh (the spec ignores a skinned node's own transform).
    pub transform: [f32; 16],
    /// For each morph target of the glTF mesh, in the file's order, its index in
    /// [`Mesh::morph_targets`] (targets are merged by name across meshes).
    pub targets: Vec<usize>,
}

impl GltfSource {
    /// The mesh's name as faceret shows it: its own, or `mesh{index}` when it has none.
    pub fn mesh_label(&self) -> String {
        self.mesh_name
            .clone()
            .unwrap_or_else(|| format!("mesh{}", self.mesh))
    }
}

/// A blendshape: per-vertex offsets from the rest positions.
#[derive(Debug, Clone, PartialEq)]
pub struct MorphTarget {
    pub name: String,
    pub deltas: Vec<[f32; 3]>,
}

/// A triangle mesh in the file's own vertex order (so landmark indices stay valid).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    pub parts: Vec<Part>,
    pub morph_targets: Vec<MorphTarget>,
}

impl Mesh {
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Checks what every later stage relies on: a non-empty mesh, finite coordinates, triangle
    /// indices in range, and morph targets the size of the mesh. `context` names the source file.
    pub fn validate(&self, context: &str) -> Result<()> {
        if self.positions.is_empty() {
            return Err(Error::invalid(context, "the mesh has no vertices"));
        }
        if self.triangles.is_empty() {
            return Err(Error::invalid(context, "the mesh has no triangles"));
        }
        if let Some(v) = self
            .positions
            .iter()
            .position(|p| p.iter().any(|c| !c.is_finite()))
        {
            return Err(Error::invalid(
                context,
                format!(
                    "vertex {v} has a non-finite coordinate {:?}",
                    self.positions[v]
                ),
            ));
        }
        let n = self.positions.len() as u64;
        if let Some(t) = self
            .triangles
            .iter()
            .position(|t| t.iter().any(|&i| u64::from(i) >= n))
        {
            return Err(Error::invalid(
                context,
                format!(
                    "triangle {t} {:?} refers past the last vertex ({} vertices)",
                    self.triangles[t], n
                ),
            ));
        }
        for target in &self.morph_targets {
            if target.deltas.len() != self.positions.len() {
                return Err(Error::invalid(
                    context,
                    format!(
                        "morph target '{}' has {} offsets for {} vertices",
                        target.name,
                        target.deltas.len(),
                        self.positions.len()
                    ),
                ));
            }
            if target.deltas.iter().flatten().any(|c| !c.is_finite()) {
                return Err(Error::invalid(
                    context,
                    format!("morph target '{}' has a non-finite offset", target.name),
                ));
            }
        }
        Ok(())
    }

    /// Index of the morph target called `name` (exact match).
    pub fn morph_target_index(&self, name: &str) -> Option<usize> {
        self.morph_targets.iter().position(|t| t.name == name)
    }

    /// Rest positions plus the weighted morph targets, written into `out` (resized to fit).
    /// `weights[i]` drives `morph_targets[i]`; missing weights count as zero.
    pub fn blend_into(&self, weights: &[f32], out: &mut Vec<[f32; 3]>) {
        out.clear();
        out.extend_from_slice(&self.positions);
        for (target, &w) in self.morph_targets.iter().zip(weights) {
            if w == 0.0 {
                continue;
            }
            for (p, d) in out.iter_mut().zip(&target.deltas) {
                p[0] += w * d[0];
                p[1] += w * d[1];
                p[2] += w * d[2];
            }
        }
    }

    /// Unique undirected edges of the triangulation, each as `(low, high)`, sorted.
    pub fn edges(&self) -> Vec<(u32, u32)> {
        let mut edges: Vec<(u32, u32)> = self
            .triangles
            .iter()
            .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
            .filter(|(a, b)| a != b)
            .map(|(a, b)| (a.min(b), a.max(b)))
            .collect();
        edges.sort_unstable();
        edges.dedup();
        edges
    }
}
