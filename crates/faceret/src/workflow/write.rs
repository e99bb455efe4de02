//! The GLB of a run in its form: B's rig weights, the compact form or the exact form on B's mesh (or
//! `--target-rig`'s, in its file's space), or any of them into `--into`'s avatar.

use std::path::Path;

use super::options::Form;
use super::passes::Results;
use super::target::TargetRig;
use crate::animation::{Animation, AnimationData};
use crate::error::{Error, Result};
use crate::io::gltf_write::{
    normal_offsets, vertex_normals, write_glb, write_glb_with, TargetNormals,
};
use crate::mesh::{Mesh, MorphTarget};
use crate::output::into::{write_into, Avatar, FaceMesh, IntoAnimation, IntoForm, IntoReport};

/// Writes the GLB in its form (B's mesh, or into the avatar); returns a line saying what.
pub fn write_glb_output(
    rig: &TargetRig,
    form: Form,
    results: &mut Results,
    animation: &GlbAnimation,
    path: &Path,
) -> Result<String> {
    let cannot = |e: Error| e.context(format!("cannot write {}", path.display()));
    let weights_animation = |names: Vec<String>, values: Vec<f32>| Animation {
        name: animation.name.to_string(),
        fps: animation.fps,
        data: AnimationData::Weights { names, values },
    };
    match (rig, form) {
        (TargetRig::Avatar(a), _) => {
            let (avatar, face) = (&a.0, &a.1);
            let report = write_avatar(avatar, face, animation, form, results, path)?;
            let driven: Vec<String> = report
                .driven
                .iter()
                .map(|(m, t)| format!("'{m}' ({t} target{})", if *t == 1 { "" } else { "s" }))
                .collect();
            let added = match report.added_targets {
                0 => String::new(),
                k => format!(" ({k} morph targets added to the face)"),
            };
            Ok(format!(
                "into {}: the whole avatar kept; the animation drives {}{added}",
                avatar.path.display(),
                driven.join(", ")
            ))
        }
        (_, Form::Rig) => {
            let fit = results.fit.as_ref().ok_or_else(|| missing("the rig fit"))?;
            let anim = weights_animation(fit.target_names.clone(), fit.weights.clone());
            write_glb(path, &rig.written_mesh(animation.rest), &[anim]).map_err(cannot)?;
            Ok(format!(
                "rig: {} morph targets, one weight each per frame",
                fit.target_names.len()
            ))
        }
        (_, Form::Compact) => {
            let c = results
                .compacted
                .as_ref()
                .ok_or_else(|| missing("the compact form"))?;
            let mut mesh = c.mesh(&rig.written_mesh(animation.rest));
            let mut normal_offsets = c.normal_offsets.clone();
            if let Some(s) = rig.placement() {
                for t in &mut mesh.morph_targets {
                    t.deltas.iter_mut().for_each(|d| *d = s.offset(*d));
                }
                for n in normal_offsets.iter_mut().flatten() {
                    *n = s.normal_offset(*n);
                }
            }
            let names = c.targets.iter().map(|t| t.name.clone()).collect();
            let anim = weights_animation(names, c.weights.clone());
            let normals = TargetNormals::Given(&normal_offsets);
            write_glb_with(path, &mesh, &[anim], normals).map_err(cannot)?;
            Ok(format!("compact: {} morph targets", c.targets.len()))
        }
        (_, Form::Exact) => {
            let mut rest = rig.written_mesh(animation.rest);
            rest.morph_targets.clear();
            let mut positions = std::mem::take(&mut results.kept);
            if let Some(s) = rig.placement() {
                positions.iter_mut().for_each(|p| *p = s.apply(*p));
            }
            let anim = Animation {
                name: animation.name.to_string(),
                fps: animation.fps,
                data: AnimationData::Shapes {
                    vertex_count: rest.vertex_count(),
                    positions,
                },
            };
            write_glb(path, &rest, &[anim]).map_err(cannot)?;
            Ok(format!(
                "exact: one morph target per frame ({})",
                animation.frames
            ))
        }
    }
}

/// What the GLB's animation is.
pub struct GlbAnimation<'a> {
    pub name: &'a str,
    pub fps: f32,
    pub frames: usize,
    pub rest: &'a Mesh,
}

/// The GLB forms into the avatar.
fn write_avatar(
    avatar: &Avatar,
    face: &FaceMesh,
    animation: &GlbAnimation,
    form: Form,
    results: &Results,
    out: &Path,
) -> Result<IntoReport> {
    let (fit, compacted, kept) = (
        results.fit.as_ref(),
        results.compacted.as_ref(),
        &results.kept,
    );
    let exact_targets;
    let exact_normals;
    let exact_weights;
    let into_form = match form {
        Form::Rig => IntoForm::Rig {
            weights: &fit.ok_or_else(|| missing("the rig fit"))?.weights,
        },
        Form::Compact => {
            let c = compacted.ok_or_else(|| missing("the compact form"))?;
            IntoForm::Targets {
                targets: &c.targets,
                normal_offsets: &c.normal_offsets,
                weights: &c.weights,
                step: false,
            }
        }
        Form::Exact => {
            let rest = &animation.rest;
            let v = rest.vertex_count();
            let rest_normals = vertex_normals(&rest.positions, &rest.triangles);
            exact_targets = kept
                .chunks_exact(v)
                .enumerate()
                .map(|(f, frame)| MorphTarget {
                    name: format!("frame{f}"),
                    deltas: frame
                        .iter()
                        .zip(&rest.positions)
                        .map(|(p, r)| [p[0] - r[0], p[1] - r[1], p[2] - r[2]])
                        .collect(),
                })
                .collect::<Vec<_>>();
            exact_normals = kept
                .chunks_exact(v)
                .map(|frame| normal_offsets(frame, &rest.triangles, &rest_normals))
                .collect::<Vec<_>>();
            let n = exact_targets.len();
            let mut w = vec![0.0f32; n * n];
            for f in 0..n {
                w[f * n + f] = 1.0;
            }
            exact_weights = w;
            IntoForm::Targets {
                targets: &exact_targets,
                normal_offsets: &exact_normals,
                weights: &exact_weights,
                step: true,
            }
        }
    };
    let anim = IntoAnimation {
        name: animation.name,
        fps: animation.fps,
        frames: animation.frames,
        form: into_form,
    };
    write_into(avatar, face, &anim, out)
        .map_err(|e| e.context(format!("cannot write {}", out.display())))
}

/// A result the plan makes for its form is not there: a bug of the plan, said as an error
/// rather than a panic.
pub fn missing(what: &str) -> Error {
    Error::request(format!("{what} is missing"))
}
