//! The source take of `faceret run`: a glTF morph-target animation, a folder of OBJ frames, or
//! a rig driven by a Live Link Face CSV, turned into frames of the bundle's source character —
//! picked out of a whole avatar when the file holds more than that character (`part`).

use std::path::Path;

use anyhow::{bail, Context, Result};
use faceret::output::curves::BindingReport;
use faceret::{Animation, AnimationData, Mesh, RigSampler};

use super::RunArgs;
use faceret::workflow::part::{self, pick_character, Wanted};

/// The take, ready to be played frame by frame.
pub struct Source {
    pub name: String,
    pub fps: f32,
    pub count: usize,
    pub vertex_count: usize,
    /// Notes for the user (several animations in the file, ...).
    pub notes: Vec<String>,
    /// How the curves bound to the rig (weights animations).
    pub binding: Option<BindingReport>,
    /// The frames: the take played on the source character.
    pub frames: RigSampler,
}

/// Reads the take named by `args`: frames of the character `wanted` (the bundle's input
/// character), picked out of the file (`--source-part`).
pub fn load_source(args: &RunArgs, wanted: &Wanted) -> Result<Source> {
    let input = &args.input;
    let part = args.source_part.as_deref();
    let fps = args.fps.unwrap_or(faceret::io::DEFAULT_FPS);
    if !(fps.is_finite() && fps > 0.0) {
        bail!("--fps must be a positive number, not {fps}");
    }
    if let Some(csv) = &args.curves {
        let rig = faceret::io::load_mesh(input)
            .with_context(|| format!("cannot read the rig {}", input.display()))?;
        let (rig, notes) = pick_character(input, rig, part, wanted)?;
        let anim = faceret::io::livelink::load_livelink_csv(csv)
            .with_context(|| format!("cannot read the curves {}", csv.display()))?;
        let what = format!("{} on the rig {}", csv.display(), input.display());
        return sampled_source(input, &what, rig, anim, notes);
    }
    if input.is_dir() {
        let scene = faceret::io::objseq::load_obj_sequence_fps(input, fps)
            .with_context(|| format!("cannot read the OBJ sequence {}", input.display()))?;
        let mesh = scene
            .mesh
            .with_context(|| format!("{}: no frames", input.display()))?;
        let anim = scene
            .animations
            .into_iter()
            .next()
            .with_context(|| format!("{}: no frames", input.display()))?;
        let AnimationData::Shapes {
            vertex_count,
            positions,
        } = anim.data
        else {
            bail!("{}: not an OBJ sequence", input.display());
        };
        if mesh.vertex_count() != vertex_count {
            bail!(
                "{}: the first frame has {} vertices but the frames {vertex_count}",
                input.display(),
                mesh.vertex_count()
            );
        }
        // The first frame's objects and groups tell the parts apart (frames are posed, so
        // no shape is compared and nothing is carried: the frames are taken as they are).
        let picked = part::pick(input, mesh, part, wanted)?;
        let notes = picked.note.clone().into_iter().collect();
        let (vertex_count, positions) = match &picked.to_full {
            None => (vertex_count, positions),
            Some(to_full) => (to_full.len(), gather(&positions, vertex_count, to_full)),
        };
        let data = AnimationData::Shapes {
            vertex_count,
            positions,
        };
        let anim = Animation { data, ..anim };
        let what = input.display().to_string();
        return sampled_source(input, &what, picked.mesh, anim, notes);
    }
    let scene = faceret::io::load_scene(input, fps)
        .with_context(|| format!("cannot read {}", input.display()))?;
    let mesh = scene.mesh.with_context(|| {
        format!(
            "{}: holds no mesh (a Live Link Face CSV goes with --curves and a rig)",
            input.display()
        )
    })?;
    let (mesh, mut notes) = pick_character(input, mesh, part, wanted)?;
    let total = scene.animations.len();
    let chosen = match &args.animation {
        Some(sel) => pick_animation(input, &scene.animations, sel)?,
        None => 0,
    };
    let Some(anim) = scene.animations.into_iter().nth(chosen) else {
        bail!(
            "{}: holds no animation to retarget (a rig with morph targets needs --curves, an \
             animation in the file, or use a folder of OBJ frames)",
            input.display()
        );
    };
    if total > 1 && args.animation.is_none() {
        notes.push(format!(
            "{total} animations in the file: retargeting the first (--animation)"
        ));
    }
    sampled_source(input, &input.display().to_string(), mesh, anim, notes)
}

/// The vertices `to_full` of every frame of `vertex_count` positions.
fn gather(positions: &[[f32; 3]], vertex_count: usize, to_full: &[u32]) -> Vec<[f32; 3]> {
    positions
        .chunks_exact(vertex_count.max(1))
        .flat_map(|frame| to_full.iter().map(|&v| frame[v as usize]))
        .collect()
}

fn pick_animation(input: &Path, animations: &[Animation], sel: &str) -> Result<usize> {
    let by_name = animations.iter().position(|a| a.name == sel);
    let by_index = sel.parse::<usize>().ok().filter(|&i| i < animations.len());
    by_name.or(by_index).with_context(|| {
        let names: Vec<String> = animations
            .iter()
            .enumerate()
            .map(|(i, a)| format!("{i} '{}'", a.name))
            .collect();
        format!(
            "{}: no animation '{sel}' (it has: {})",
            input.display(),
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        )
    })
}

/// The take `anim` played on `rig` (the curves bound to its morph targets once); `what` names
/// the files in errors.
fn sampled_source(
    input: &Path,
    what: &str,
    rig: Mesh,
    anim: Animation,
    notes: Vec<String>,
) -> Result<Source> {
    let count = anim.frame_count();
    if count == 0 {
        bail!(
            "{}: the animation '{}' has no frames",
            input.display(),
            anim.name
        );
    }
    let (name, fps) = (anim.name.clone(), anim.fps);
    let frames = RigSampler::new(what, rig, anim)?;
    let binding = match (frames.binding(), frames.animation().map(|a| &a.data)) {
        (Some(b), Some(AnimationData::Weights { names, .. })) => {
            Some(BindingReport::new(names, b, frames.rig()))
        }
        _ => None,
    };
    Ok(Source {
        name,
        fps,
        count,
        vertex_count: frames.rig().vertex_count(),
        notes,
        binding,
        frames,
    })
}
