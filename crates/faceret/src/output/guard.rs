//! Outputs never go over what a run reads, nor over each other.
//!
//! An [`OutputGuard`] is told every file the run reads (bundle files, every input frame, rigs,
//! curves, the avatar and the files it refers to) and every output; [`OutputGuard::output`]
//! refuses an output whose path is one of them (compared by canonical path, so `./x` and a
//! symlinked folder are caught) and one that is not a regular file or absent
//! ([`crate::io::check_replaceable`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The paths a run reads and writes.
#[derive(Debug, Default, Clone)]
pub struct OutputGuard {
    /// Canonical path → what it is ("the bundle's model.onnx", "input frame ...").
    inputs: HashMap<PathBuf, String>,
    outputs: HashMap<PathBuf, String>,
}

impl OutputGuard {
    pub fn new() -> OutputGuard {
        OutputGuard::default()
    }

    /// Records a file the run reads; `what` names it in errors.
    pub fn input(&mut self, path: &Path, what: impl Into<String>) {
        self.inputs.insert(canonical(path), what.into());
    }

    /// Records every file of a bundle folder (the manifest, the model, the rest meshes and
    /// landmark files — everything in it, so a future member is covered too).
    pub fn bundle(&mut self, dir: &Path) {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let path = entry.path();
                if path.is_file() {
                    let name = entry.file_name().to_string_lossy().into_owned();
                    self.input(&path, format!("the bundle's {name}"));
                }
            }
        }
    }

    /// Records every regular file of a folder the run reads frames from.
    pub fn folder(&mut self, dir: &Path, what: &str) {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let path = entry.path();
                if path.is_file() {
                    self.input(&path, format!("{what} {}", path.display()));
                }
            }
        }
    }

    /// Checks an output path and records it: an error when it is an input, another output, or
    /// exists as something other than a regular file.
    pub fn output(&mut self, path: &Path, what: impl Into<String>) -> Result<()> {
        let what = what.into();
        let key = canonical(path);
        if let Some(input) = self.inputs.get(&key) {
            return Err(Error::format(
                path,
                format!(
                    "the {what} would overwrite {input}, which this run reads; choose another path"
                ),
            ));
        }
        if let Some(other) = self.outputs.get(&key) {
            return Err(Error::format(
                path,
                format!("the {what} is also the {other}; give them different paths"),
            ));
        }
        crate::io::check_replaceable(path)?;
        self.outputs.insert(key, what);
        Ok(())
    }

    /// Whether `path` is a recorded input.
    pub fn is_input(&self, path: &Path) -> bool {
        self.inputs.contains_key(&canonical(path))
    }
}

/// The canonical form of a path that may not exist yet: its folder canonicalised, joined with
/// its name (the path itself when even the folder does not exist).
pub fn canonical(path: &Path) -> PathBuf {
    if let Ok(c) = std::fs::canonicalize(path) {
        return c;
    }
    match (path.parent(), path.file_name()) {
        (Some(dir), Some(name)) => {
            let dir = if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            };
            std::fs::canonicalize(dir)
                .map(|d| d.join(name))
                .unwrap_or_else(|_| path.to_path_buf())
        }
        _ => path.to_path_buf(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_and_repeated_outputs_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("model.onnx");
        std::fs::write(&model, b"x").unwrap();
        let mut g = OutputGuard::new();
        g.bundle(dir.path());
        let e = g
            .output(&dir.path().join("./model.onnx"), "GLB")
            .unwrap_err();
        assert!(e.to_string().contains("the bundle's model.onnx"), "{e}");
        let out = dir.path().join("out.glb");
        g.output(&out, "GLB").unwrap();
        let e = g.output(&out, "CSV").unwrap_err();
        assert!(e.to_string().contains("also the GLB"), "{e}");
        #[cfg(unix)]
        {
            let link = dir.path().join("link.glb");
            std::os::unix::fs::symlink(&model, &link).unwrap();
            // A symlink to an input is the input.
            assert!(g.output(&link, "GLB").is_err());
            let dangling = dir.path().join("dangling.glb");
            std::os::unix::fs::symlink(dir.path().join("nowhere"), &dangling).unwrap();
            let e = g.output(&dangling, "GLB").unwrap_err();
            assert!(e.to_string().contains("symbolic link"), "{e}");
        }
    }
}
