//! The source take of a run: a glTF morph-target animation, a folder of OBJ frames, or a rig
//! driven by a Live Link Face CSV, turned into frames of the bundle's source character —
//! picked out of a whole avatar when the file holds more than that character ([`part`]).
//!
//! [`read_character`] is the file and the character in it (with the animation it holds, if
//! any): what the viewer opens. [`load_source`] is that take made ready to play, as `faceret
//! run` needs it (an animation is required).

use std::path::Path;

use super::part::{self, pick_character, Wanted};
use crate::animation::{Animation, AnimationData, RigSampler};
use crate::bundle::Character;
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::output::curves::BindingReport;

/// Where the take comes from (`faceret run`'s input, `--source-part`, `--fps`, `--curves` and
/// `--animation`).
#[derive(Debug, Clone, Copy)]
pub struct SourceSpec<'a> {
    /// The animation file, the folder of OBJ frames, or (with `curves`) the rig.
    pub input: &'a Path,
    /// The input's mesh that is the character, by name.
    pub part: Option<&'a str>,
    /// How often a glTF animation is sampled, and the rate of an OBJ sequence (default
    /// [`crate::io::DEFAULT_FPS`]).
    pub fps: Option<f32>,
    /// A Live Link Face CSV whose curves drive the input rig's morph targets.
    pub curves: Option<&'a Path>,
    /// Which glTF animation (name or index; default the first).
    pub animation: Option<&'a str>,
}

impl<'a> SourceSpec<'a> {
    /// The take `input`, every option at its default.
    pub fn new(input: &'a Path) -> Self {
        SourceSpec {
            input,
            part: None,
            fps: None,
            curves: None,
            animation: None,
        }
    }
}

/// One of the bundle's characters as a file is searched for it ([`BundleCharacter::wanted`]
/// is what [`read_character`] and [`load_source`] pick): the engine's input character, or B as
/// `--target-rig` looks for it.
pub struct BundleCharacter<'a> {
    character: &'a Character,
    what: &'static str,
    option: &'static str,
    bundle_file: String,
}

impl<'a> BundleCharacter<'a> {
    /// The engine's input character `character`: the bundle's A, or B for a run from B to A
    /// (`reverse`, which only changes what messages call it); `--source-part` names it.
    pub fn source(character: &'a Character, reverse: bool) -> Self {
        let what = if reverse {
            "target character"
        } else {
            "source character"
        };
        BundleCharacter::new(character, what, "--source-part")
    }

    /// The bundle's target character B, which `--part` names (as `--target-rig` picks it).
    pub fn target(character: &'a Character) -> Self {
        BundleCharacter::new(character, "target character", "--part")
    }

    fn new(character: &'a Character, what: &'static str, option: &'static str) -> Self {
        BundleCharacter {
            character,
            what,
            option,
            bundle_file: format!("'{}', {}", character.name, character.rest_path.display()),
        }
    }

    pub fn wanted(&self) -> Wanted<'_> {
        Wanted {
            what: self.what,
            rest: &self.character.rest.positions,
            bundle_file: &self.bundle_file,
            option: self.option,
        }
    }
}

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

/// The character picked out of a take's file, with the animation chosen from it.
pub struct CharacterTake {
    /// The character's mesh (its own morph targets), in the bundle's space when it was the
    /// character placed otherwise.
    pub mesh: Mesh,
    /// The animation played on it (`None`: the file holds none).
    pub animation: Option<Animation>,
    /// What names the files in errors of the animation (the CSV on the rig, the file).
    pub what: String,
    /// Notes for the user (which mesh was picked, several animations in the file, ...).
    pub notes: Vec<String>,
}

/// Reads the take `spec` names: frames of the character `wanted` (the bundle's input
/// character), picked out of the file (`--source-part`).
pub fn load_source(spec: &SourceSpec, wanted: &Wanted) -> Result<Source> {
    let input = spec.input;
    let take = read_character(spec, wanted)?;
    let Some(anim) = take.animation else {
        return Err(Error::request(format!(
            "{}: holds no animation to retarget (a rig with morph targets needs --curves, an \
             animation in the file, or use a folder of OBJ frames)",
            input.display()
        )));
    };
    sampled_source(input, &take.what, take.mesh, anim, take.notes)
}

/// The character `wanted` in the take's file and the animation chosen from it (see
/// [`SourceSpec`]); a glTF file without an animation gives the mesh alone.
pub fn read_character(spec: &SourceSpec, wanted: &Wanted) -> Result<CharacterTake> {
    let input = spec.input;
    let part = spec.part;
    let fps = spec.fps.unwrap_or(crate::io::DEFAULT_FPS);
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::request(format!(
            "--fps must be a positive number, not {fps}"
        )));
    }
    if let Some(csv) = spec.curves {
        let rig = crate::io::load_mesh(input)
            .map_err(|e| e.context(format!("cannot read the rig {}", input.display())))?;
        let (rig, notes) = pick_character(input, rig, part, wanted)?;
        let anim = crate::io::livelink::load_livelink_csv(csv)
            .map_err(|e| e.context(format!("cannot read the curves {}", csv.display())))?;
        let what = format!("{} on the rig {}", csv.display(), input.display());
        return Ok(CharacterTake {
            mesh: rig,
            animation: Some(anim),
            what,
            notes,
        });
    }
    if input.is_dir() {
        return read_obj_sequence(input, part, fps, wanted);
    }
    read_scene(spec, fps, wanted)
}

/// A folder of OBJ frames: the character picked out of the first frame, every frame cut to it.
fn read_obj_sequence(
    input: &Path,
    part: Option<&str>,
    fps: f32,
    wanted: &Wanted,
) -> Result<CharacterTake> {
    let no_frames = || Error::request(format!("{}: no frames", input.display()));
    let scene = crate::io::objseq::load_obj_sequence_fps(input, fps)
        .map_err(|e| e.context(format!("cannot read the OBJ sequence {}", input.display())))?;
    let mesh = scene.mesh.ok_or_else(no_frames)?;
    let anim = scene.animations.into_iter().next().ok_or_else(no_frames)?;
    let AnimationData::Shapes {
        vertex_count,
        positions,
    } = anim.data
    else {
        return Err(Error::request(format!(
            "{}: not an OBJ sequence",
            input.display()
        )));
    };
    if mesh.vertex_count() != vertex_count {
        return Err(Error::request(format!(
            "{}: the first frame has {} vertices but the frames {vertex_count}",
            input.display(),
            mesh.vertex_count()
        )));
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
    Ok(CharacterTake {
        mesh: picked.mesh,
        animation: Some(Animation { data, ..anim }),
        what: input.display().to_string(),
        notes,
    })
}

/// A glTF (or OBJ) file: the character picked out of its mesh, the animation `--animation`
/// names (default the first).
fn read_scene(spec: &SourceSpec, fps: f32, wanted: &Wanted) -> Result<CharacterTake> {
    let input = spec.input;
    let scene = crate::io::load_scene(input, fps)
        .map_err(|e| e.context(format!("cannot read {}", input.display())))?;
    let mesh = scene.mesh.ok_or_else(|| {
        Error::request(format!(
            "{}: holds no mesh (a Live Link Face CSV goes with --curves and a rig)",
            input.display()
        ))
    })?;
    let (mesh, mut notes) = pick_character(input, mesh, spec.part, wanted)?;
    let total = scene.animations.len();
    let chosen = match spec.animation {
        Some(sel) => pick_animation(input, &scene.animations, sel)?,
        None => 0,
    };
    let animation = scene.animations.into_iter().nth(chosen);
    if animation.is_some() && total > 1 && spec.animation.is_none() {
        notes.push(format!(
            "{total} animations in the file: retargeting the first (--animation)"
        ));
    }
    Ok(CharacterTake {
        mesh,
        animation,
        what: input.display().to_string(),
        notes,
    })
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
    by_name.or(by_index).ok_or_else(|| {
        let names: Vec<String> = animations
            .iter()
            .enumerate()
            .map(|(i, a)| format!("{i} '{}'", a.name))
            .collect();
        Error::request(format!(
            "{}: no animation '{sel}' (it has: {})",
            input.display(),
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        ))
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
        return Err(Error::request(format!(
            "{}: the animation '{}' has no frames",
            input.display(),
            anim.name
        )));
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
