//! B's rig, whose weights a run solves and on which it writes the take: the bundle's target
//! rest mesh, a rig file's mesh that is B (`--target-rig`, carried into B's space), or a whole
//! avatar and the face mesh in it (`--into`, found by [`Avatar::find_face`]).

use std::path::{Path, PathBuf};

use super::part::{pick, Wanted};
use crate::bundle::Character;
use crate::error::{Error, Result};
use crate::mesh::{Mesh, MorphTarget};
use crate::output::into::{Avatar, FaceMesh};
use crate::output::similarity::{Similarity, SimilarityFit};

/// Where B's rig comes from (`faceret run`'s `--into`, `--target-rig` and `--part`).
#[derive(Debug, Clone, Copy, Default)]
pub struct TargetSpec<'a> {
    /// The user's avatar: the rig is its face mesh, and the take is written into it.
    pub into: Option<&'a Path>,
    /// A file with B's mesh and its morph targets, in any scale and placement.
    pub target_rig: Option<&'a Path>,
    /// B's mesh in `into` or `target_rig`, by name.
    pub part: Option<&'a str>,
}

/// The rig whose weights are solved: where its targets come from and how to write it.
pub enum TargetRig {
    /// The bundle's target rest mesh (with its targets).
    Bundle(Mesh),
    /// `--target-rig`: B's mesh in the file's own space, B's rest shape → it, its targets
    /// carried into B's space, and which mesh of the file it is (when it has several).
    File {
        mesh: Mesh,
        fit: SimilarityFit,
        in_b_space: Vec<MorphTarget>,
        note: Option<String>,
    },
    /// `--into`: the avatar's face mesh.
    Avatar(Box<(Avatar, FaceMesh)>),
}

impl TargetRig {
    /// B's rig as `spec` says, for the bundle's character `target` (B, or A for a run from B
    /// to A). What is worth saying on the way is pushed to `notes` (an FBX avatar read as the
    /// GLB Blender makes of it), also when it then fails.
    pub fn open(target: &Character, spec: &TargetSpec, notes: &mut Vec<String>) -> Result<Self> {
        if let Some(path) = spec.into {
            return open_avatar(target, path, spec.part, notes);
        }
        let Some(path) = spec.target_rig else {
            if let Some(part) = spec.part {
                return Err(Error::invalid(
                    format!("--part {part}"),
                    "names B's mesh in --into or --target-rig, and neither is given",
                ));
            }
            return Ok(TargetRig::Bundle(target.rest.clone()));
        };
        open_rig_file(target, path, spec.part)
    }

    /// The rig's morph targets in B's space.
    pub fn targets(&self) -> Vec<MorphTarget> {
        match self {
            TargetRig::Bundle(m) => m.morph_targets.clone(),
            TargetRig::File { in_b_space, .. } => in_b_space.clone(),
            TargetRig::Avatar(a) => a.1.targets_in_b_space(),
        }
    }

    /// The mesh a plain GLB is written on: `--target-rig`'s (in its file's space), else B's
    /// rest mesh; no parts.
    pub fn written_mesh(&self, bundle_rest: &Mesh) -> Mesh {
        let mut mesh = match self {
            TargetRig::File { mesh, .. } => mesh.clone(),
            _ => bundle_rest.clone(),
        };
        mesh.parts.clear();
        mesh
    }

    /// B's space → the written mesh's, when it is not the bundle's.
    pub fn placement(&self) -> Option<&Similarity> {
        match self {
            TargetRig::File { fit, .. } => Some(&fit.similarity),
            _ => None,
        }
    }

    /// What the rig is, for the user: `the bundle's target rig (18 morph targets)`.
    pub fn describe(&self) -> String {
        match self {
            TargetRig::Bundle(m) => format!(
                "the bundle's target rig ({} morph targets)",
                m.morph_targets.len()
            ),
            TargetRig::File { mesh, .. } => {
                format!("--target-rig ({} morph targets)", mesh.morph_targets.len())
            }
            TargetRig::Avatar(a) => format!(
                "the avatar's face mesh '{}' ({} morph targets)",
                a.1.name,
                a.1.placed.morph_targets.len()
            ),
        }
    }
}

/// `--into`: the avatar at `path` and its face mesh (`part` names it).
fn open_avatar(
    target: &Character,
    path: &Path,
    part: Option<&str>,
    notes: &mut Vec<String>,
) -> Result<TargetRig> {
    let cannot = |e: Error| e.context(format!("cannot read the avatar {}", path.display()));
    // An FBX avatar is read, and written, as the GLB Blender makes of it.
    let file: PathBuf = crate::io::gltf_file(path).map_err(cannot)?;
    if file != path {
        notes.push(format!(
            "{} is read as the GLB Blender makes of it ({})",
            path.display(),
            file.display()
        ));
    }
    let avatar = Avatar::load(&file).map_err(cannot)?;
    let face = avatar.find_face(&target.rest.positions, part)?;
    Ok(TargetRig::Avatar(Box::new((avatar, face))))
}

/// `--target-rig`: its mesh that is B (`part` names it), which must be B's shape up to a
/// similarity; its targets carried into B's space.
fn open_rig_file(target: &Character, path: &Path, part: Option<&str>) -> Result<TargetRig> {
    let file = crate::io::load_mesh(path)
        .map_err(|e| e.context(format!("cannot read the target rig {}", path.display())))?;
    let bundle_file = format!("'{}', {}", target.name, target.rest_path.display());
    let wanted = Wanted {
        what: "target character",
        rest: &target.rest.positions,
        bundle_file: &bundle_file,
        option: "--part",
    };
    let picked = pick(path, file, part, &wanted)?;
    let fit = match &picked.fit {
        Some(fit) if picked.is_the_character() => fit.clone(),
        other => {
            return Err(Error::format(
                path,
                format!(
                    "the target rig has B's {} vertices but not its shape (a vertex is {:.3}% \
                     of the mesh's size away after the best scale, rotation and translation)",
                    picked.mesh.vertex_count(),
                    100.0
                        * other
                            .as_ref()
                            .map_or(f64::INFINITY, |f| f.relative_residual())
                ),
            ))
        }
    };
    let s = &fit.similarity;
    let in_b_space = picked
        .mesh
        .morph_targets
        .iter()
        .map(|t| MorphTarget {
            name: t.name.clone(),
            deltas: t.deltas.iter().map(|&d| s.offset_back(d)).collect(),
        })
        .collect();
    Ok(TargetRig::File {
        mesh: picked.mesh,
        fit,
        in_b_space,
        note: picked.note,
    })
}
