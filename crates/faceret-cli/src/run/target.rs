//! B's rig, whose weights are solved and on which the output is written: the bundle's target
//! rest mesh, `--target-rig` (its mesh that is B, carried into B's space), or `--into`'s
//! avatar and its face mesh.

use anyhow::{bail, Context, Result};
use faceret::output::into::{Avatar, FaceMesh};
use faceret::output::similarity::{Similarity, SimilarityFit};
use faceret::{Mesh, MorphTarget};

use super::part::{self, Wanted};
use super::RunArgs;

/// The rig whose weights are solved: where its targets come from and how to write it.
pub(super) enum TargetRig {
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
    /// The rig's morph targets in B's space.
    pub(super) fn targets(&self) -> Vec<MorphTarget> {
        match self {
            TargetRig::Bundle(m) => m.morph_targets.clone(),
            TargetRig::File { in_b_space, .. } => in_b_space.clone(),
            TargetRig::Avatar(a) => a.1.targets_in_b_space(),
        }
    }

    /// The mesh a plain GLB is written on: `--target-rig`'s (in its file's space), else B's
    /// rest mesh; no parts.
    pub(super) fn written_mesh(&self, bundle_rest: &Mesh) -> Mesh {
        let mesh = match self {
            TargetRig::File { mesh, .. } => mesh.clone(),
            _ => bundle_rest.clone(),
        };
        strip_parts(mesh)
    }

    /// B's space → the written mesh's, when it is not the bundle's.
    pub(super) fn placement(&self) -> Option<&Similarity> {
        match self {
            TargetRig::File { fit, .. } => Some(&fit.similarity),
            _ => None,
        }
    }

    pub(super) fn describe(&self) -> String {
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

/// B's rig: `--into`'s face mesh, `--target-rig` (its mesh that is B), or the bundle's target
/// rest mesh.
pub(super) fn target_rig(args: &RunArgs, target: &faceret::bundle::Character) -> Result<TargetRig> {
    let rest = &target.rest;
    if let Some(path) = &args.into {
        // An FBX avatar is read, and written, as the GLB Blender makes of it.
        let file = faceret::io::gltf_file(path)
            .with_context(|| format!("cannot read the avatar {}", path.display()))?;
        if file != *path {
            crate::emit(&format!(
                "note: {} is read as the GLB Blender makes of it ({})\n",
                path.display(),
                file.display()
            ))?;
        }
        let avatar = Avatar::load(&file)
            .with_context(|| format!("cannot read the avatar {}", path.display()))?;
        let face = avatar.find_face(&rest.positions, args.part.as_deref())?;
        return Ok(TargetRig::Avatar(Box::new((avatar, face))));
    }
    let Some(path) = &args.target_rig else {
        if let Some(part) = &args.part {
            bail!("--part {part}: names B's mesh in --into or --target-rig, and neither is given");
        }
        return Ok(TargetRig::Bundle(rest.clone()));
    };
    let file = faceret::io::load_mesh(path)
        .with_context(|| format!("cannot read the target rig {}", path.display()))?;
    let bundle_file = format!("'{}', {}", target.name, target.rest_path.display());
    let wanted = Wanted {
        what: "target character",
        rest: &rest.positions,
        bundle_file: &bundle_file,
        option: "--part",
    };
    let picked = part::pick(path, file, args.part.as_deref(), &wanted)?;
    let fit =
        match &picked.fit {
            Some(fit) if picked.is_the_character() => fit.clone(),
            other => bail!(
            "{}: the target rig has B's {} vertices but not its shape (a vertex is {:.3}% of the \
             mesh's size away after the best scale, rotation and translation)",
            path.display(),
            picked.mesh.vertex_count(),
            100.0 * other.as_ref().map_or(f64::INFINITY, |f| f.relative_residual())
        ),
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

fn strip_parts(mut mesh: Mesh) -> Mesh {
    mesh.parts.clear();
    mesh
}
