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
