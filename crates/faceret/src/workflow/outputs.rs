//! What a run writes and where: the form (the one asked for, else B's rig when it has morph
//! targets, else the compact form) and the GLB's path (beside the input, or beside the avatar
//! with `--into`). What they may not overwrite is [`super::guard`]'s.

use std::path::{Path, PathBuf};

use super::options::{Form, RunOptions};
use super::target::TargetRig;
use crate::error::{Error, Result};
use crate::mesh::MorphTarget;

/// What the run writes.
#[derive(Debug, Clone)]
pub struct Outputs {
    pub form: Form,
    /// The rig weights are solved (the rig form, or --curves-out).
    pub needs_rig: bool,
    pub write_glb: bool,
    pub glb_path: PathBuf,
}

/// The form (asked, else B's rig when it has targets, else compact) and the outputs.
pub fn plan_outputs(
    options: &RunOptions,
    rig: &TargetRig,
    rig_targets: &[MorphTarget],
) -> Result<Outputs> {
    let form = match options.form {
        Some(form) => form,
        None if rig_targets.is_empty() => Form::Compact,
        None => Form::Rig,
    };
    let needs_rig = form == Form::Rig || options.curves_out.is_some();
    if needs_rig && rig_targets.is_empty() {
        return Err(Error::request(format!(
            "{} has no morph targets to solve weights for; use --compact or --exact (or give \
             B's rig with --target-rig)",
            rig.describe()
        )));
    }
    let write_glb =
        options.output.is_some() || (options.obj_seq.is_none() && options.curves_out.is_none());
    let glb_path = options
        .output
        .clone()
        .unwrap_or_else(|| match &options.into {
            Some(avatar) => sibling(avatar, "_animated.glb"),
            None => sibling(&options.input, "_retargeted.glb"),
        });
    Ok(Outputs {
        form,
        needs_rig,
        write_glb,
        glb_path,
    })
}

/// `dir/STEM{suffix}` beside `path` (a folder: beside it).
fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "animation".into());
    let dir = path.parent().unwrap_or(Path::new("."));
    dir.join(format!("{stem}{suffix}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_outputs_sit_next_to_their_files() {
        assert_eq!(
            sibling(Path::new("shots/take1.glb"), "_retargeted.glb"),
            PathBuf::from("shots/take1_retargeted.glb")
        );
        assert_eq!(
            sibling(Path::new("frames"), "_retargeted.glb"),
            PathBuf::from("frames_retargeted.glb")
        );
        assert_eq!(
            sibling(Path::new("me/avatar.glb"), "_animated.glb"),
            PathBuf::from("me/avatar_animated.glb")
        );
    }
}
