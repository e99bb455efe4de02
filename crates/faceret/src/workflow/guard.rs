//! The guard of a run's outputs: it refuses any output over what the run reads (the bundle,
//! the input, curves, rigs, the avatar and its files, the program and its ONNX Runtime) or
//! over another output, before anything is retargeted — so a typo never costs an input.

use std::path::Path;

use super::options::RunOptions;
use super::outputs::Outputs;
use super::target::TargetRig;
use crate::error::{Error, Result};
use crate::output::guard::OutputGuard;
use crate::output::obj;
use crate::retarget::Retargeter;

/// Refuses outputs over anything this run reads (bundle files, input frames, curves, rigs,
/// the avatar and its files), over each other, or over anything but a regular file.
pub fn guard_outputs(
    options: &RunOptions,
    model: &Path,
    engine: &Retargeter,
    rig: &TargetRig,
    plan: &Outputs,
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
    if options.input.is_dir() {
        guard.folder(&options.input, "the input frame");
    } else {
        guard.input(
            &options.input,
            format!("the input {}", options.input.display()),
        );
    }
    for (path, what) in [
        (&options.curves, "curves"),
        (&options.target_rig, "target rig"),
        (&options.into, "avatar"),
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
            return Err(Error::request(format!(
                "{}: faceret writes binary glTF; give the output a .glb name",
                plan.glb_path.display()
            )));
        }
        guard.output(&plan.glb_path, "output GLB")?;
    }
    if let Some(csv) = &options.curves_out {
        guard.output(csv, "--curves-out CSV")?;
    }
    if let Some(dir) = &options.obj_seq {
        let canonical = crate::output::guard::canonical;
        if guard.is_input(dir) || canonical(dir) == canonical(&options.input) {
            return Err(Error::request(format!(
                "the OBJ output folder {} is the input; choose another --obj-seq",
                dir.display()
            )));
        }
        for f in 0..frames {
            guard.output(&obj::frame_file(dir, f), "OBJ frame")?;
        }
    }
    Ok(())
}

/// The running program and the ONNX Runtime library it loaded (or `ORT_DYLIB_PATH` names):
/// an output over either would replace code.
fn guard_program(guard: &mut OutputGuard) {
    if let Ok(exe) = std::env::current_exe() {
        guard.input(&exe, format!("the running program {}", exe.display()));
    }
    let named = crate::locate::env_path("ORT_DYLIB_PATH").filter(|p| p.is_file());
    for lib in crate::runtime::loaded_ort_library()
        .into_iter()
        .chain(named)
    {
        guard.input(&lib, format!("the ONNX Runtime library {}", lib.display()));
    }
}
