//! What a run writes and where: the form (the flags, else B's rig when it has morph targets,
//! else the compact form), the GLB's path, and the guard that refuses any output over what the
//! run reads (the bundle, the input, curves, rigs, the avatar and its files, the program and
//! its ONNX Runtime) or over another output.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use faceret::output::guard::OutputGuard;
use faceret::output::obj;
use faceret::workflow::target::TargetRig;
use faceret::{MorphTarget, Retargeter};

use super::RunArgs;

/// The output forms of the GLB.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Form {
    Rig,
    Compact,
    Exact,
}

/// What the run writes.
pub(super) struct Plan {
    pub(super) form: Form,
    /// The rig weights are solved (the rig form, or --curves-out).
    pub(super) needs_rig: bool,
    pub(super) write_glb: bool,
    pub(super) glb_path: PathBuf,
}

/// The form (flags, else B's rig when it has targets, else compact) and the outputs.
pub(super) fn plan(args: &RunArgs, rig: &TargetRig, rig_targets: &[MorphTarget]) -> Result<Plan> {
    let form = if args.rig {
        Form::Rig
    } else if args.compact {
        Form::Compact
    } else if args.exact {
        Form::Exact
    } else if rig_targets.is_empty() {
        Form::Compact
    } else {
        Form::Rig
    };
    let needs_rig = form == Form::Rig || args.curves_out.is_some();
    if needs_rig && rig_targets.is_empty() {
        bail!(
            "{} has no morph targets to solve weights for; use --compact or --exact (or give \
             B's rig with --target-rig)",
            rig.describe()
        );
    }
    let write_glb = args.output.is_some() || (args.obj_seq.is_none() && args.curves_out.is_none());
    let glb_path = args.output.clone().unwrap_or_else(|| match &args.into {
        Some(avatar) => sibling(avatar, "_animated.glb"),
        None => sibling(&args.input, "_retargeted.glb"),
    });
    Ok(Plan {
        form,
        needs_rig,
        write_glb,
        glb_path,
    })
}

/// Refuses outputs over anything this run reads (bundle files, input frames, curves, rigs,
/// the avatar and its files), over each other, or over anything but a regular file.
pub(super) fn guard_outputs(
    args: &RunArgs,
    model: &Path,
    engine: &Retargeter,
    rig: &TargetRig,
    plan: &Plan,
    frames: usize,
) -> Result<()> {
    let mut guard = OutputGuard::new();
    guard_program(&mut guard);
    guard.bundle(model);
    for c in [&engine.bundle().a, &engine.bundle().b] {
        for path in [&c.rest_path, &c.landmarks_path] {
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            guard.input(path, format!("the bundle's {name}"));
        }
    }
    if args.input.is_dir() {
        guard.folder(&args.input, "the input frame");
    } else {
        guard.input(&args.input, format!("the input {}", args.input.display()));
    }
    for (path, what) in [
        (&args.curves, "curves"),
        (&args.target_rig, "target rig"),
        (&args.into, "avatar"),
    ] {
        if let Some(p) = path {
            guard.input(p, format!("the {what} {}", p.display()));
        }
    }
    if let TargetRig::Avatar(a) = rig {
        for f in a.0.referenced_files() {
            guard.input(f, format!("the avatar's file {}", f.display()));
        }
    }
    if plan.write_glb {
        let gltf = plan
            .glb_path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("gltf"));
        if gltf {
            bail!(
                "{}: faceret writes binary glTF; give the output a .glb name",
                plan.glb_path.display()
            );
        }
        guard.output(&plan.glb_path, "output GLB")?;
    }
    if let Some(csv) = &args.curves_out {
        guard.output(csv, "--curves-out CSV")?;
    }
    if let Some(dir) = &args.obj_seq {
        let canonical = faceret::output::guard::canonical;
        if guard.is_input(dir) || canonical(dir) == canonical(&args.input) {
            bail!(
                "the OBJ output folder {} is the input; choose another --obj-seq",
                dir.display()
            );
        }
        for f in 0..frames {
            guard.output(&obj::frame_file(dir, f), "OBJ frame")?;
        }
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display()))?;
    }
    Ok(())
}

/// The running program and the ONNX Runtime library it loaded (or `ORT_DYLIB_PATH` names):
/// an output over either would replace code.
fn guard_program(guard: &mut OutputGuard) {
    if let Ok(exe) = std::env::current_exe() {
        guard.input(&exe, format!("the running program {}", exe.display()));
    }
    let named = faceret::locate::env_path("ORT_DYLIB_PATH").filter(|p| p.is_file());
    for lib in faceret::runtime::loaded_ort_library()
        .into_iter()
        .chain(named)
    {
        guard.input(&lib, format!("the ONNX Runtime library {}", lib.display()));
    }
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
