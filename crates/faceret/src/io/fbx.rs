//! FBX files, read as the ecosystem reads them: through Blender. [`glb_of_fbx`] converts an
//! FBX to a GLB with Blender's FBX importer (ufbx-based: binary and ASCII) and glTF exporter —
//! meshes with their shape keys as named morph targets, materials, skin, animations, units in
//! metres by the file's `UnitScaleFactor` — and the glTF reader takes it from there. The
//! converter is `python/faceret_train/core/fbx_blender.py`, embedded here and run with a Python
//! that imports `bpy`; the trainer (`core/fbx.py`) runs the same file and shares the cache, so
//! both read the same vertices (the converter's docstring says how they relate to the FBX's).
//!
//! The Python with `bpy`: `$FACERET_BLENDER_PYTHON` (then nowhere else), else
//! `$FACERET_BPY_VENV/bin/python`, `$FACERET_VENV-bpy/bin/python`, else `.venv-bpy/bin/python`
//! of the current folder or the program's folder or their parents (where `scripts/setup.sh`
//! puts it). The conversion is cached by content in `CACHE/fbx/SHA.glb` — SHA the SHA-256 of the
//! converter, a zero byte and the file; CACHE `$FACERET_CACHE`, else `$XDG_CACHE_HOME/faceret`,
//! else `~/.cache/faceret` — written atomically (a temporary name, then a rename), never beside
//! the user's file.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};

use crate::error::{Error, Result};
use crate::locate::{env_path, Places};

/// The converter, byte for byte the file the Python side runs.
const CONVERTER: &str = include_str!("../../../../python/faceret_train/core/fbx_blender.py");
/// Longest a conversion may take (a large avatar takes seconds).
const TIMEOUT: Duration = Duration::from_secs(600);
/// How much of Blender's output is kept to explain a failure.
const LOG_TAIL_BYTES: u64 = 16 * 1024;

/// The GLB Blender makes of the FBX file at `path`: converted once, then taken from the cache
/// ([`cache_dir`]).
pub fn glb_of_fbx(path: &Path) -> Result<PathBuf> {
    let folder = cache_dir().ok_or_else(|| {
        Error::format(
            path,
            "no folder for the FBX conversion cache: set FACERET_CACHE (or HOME)",
        )
    })?;
    glb_of_fbx_in(path, &folder)
}

/// [`glb_of_fbx`] with the cache in `folder`.
pub fn glb_of_fbx_in(path: &Path, folder: &Path) -> Result<PathBuf> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::format(path, "not a regular file"));
    }
    let key = cache_key(path)?;
    let glb = folder.join(format!("{key}.glb"));
    if glb.is_file() {
        return Ok(glb);
    }
    let python = blender_python().map_err(|m| Error::format(path, m))?;
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let stem = format!(".{key}.{}", std::process::id());
    let (tmp, log) = (
        folder.join(format!("{stem}.tmp.glb")),
        folder.join(format!("{stem}.log")),
    );
    let converted = convert(&python, path, &tmp, &log)
        .and_then(|()| std::fs::rename(&tmp, &glb).map_err(|e| Error::io(&glb, e)));
    let _ = std::fs::remove_file(&tmp);
    let _ = std::fs::remove_file(&log);
    converted.map(|()| glb)
}

/// The cache key: SHA-256 of the converter, a zero byte and the file, read in pieces.
fn cache_key(path: &Path) -> Result<String> {
    let mut digest = Sha256::new();
    digest.update(CONVERTER.as_bytes());
    digest.update([0u8]);
    let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut chunk = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut chunk).map_err(|e| Error::io(path, e))?;
        if n == 0 {
            break;
        }
        digest.update(&chunk[..n]);
    }
    Ok(digest
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Where converted files are kept (see the module's documentation).
pub fn cache_dir() -> Option<PathBuf> {
    if let Some(root) = env_path("FACERET_CACHE") {
        return Some(root.join("fbx"));
    }
    let base = env_path("XDG_CACHE_HOME").or_else(|| env_path("HOME").map(|h| h.join(".cache")))?;
    Some(base.join("faceret").join("fbx"))
}

/// The Python that imports `bpy`, or why there is none (one line).
pub fn blender_python() -> std::result::Result<PathBuf, String> {
    if let Some(explicit) = env_path("FACERET_BLENDER_PYTHON") {
        return if explicit.is_file() {
            Ok(explicit)
        } else {
            Err(format!(
                "FACERET_BLENDER_PYTHON={}: no such file",
                explicit.display()
            ))
        };
    }
    let mut candidates = Vec::new();
    if let Some(venv) = env_path("FACERET_BPY_VENV") {
        candidates.push(venv.join("bin/python"));
    }
    if let Some(venv) = env_path("FACERET_VENV") {
        let mut name = venv.into_os_string();
        name.push("-bpy");
        candidates.push(PathBuf::from(name).join("bin/python"));
    }
    candidates.extend(Places::here().candidates(".venv-bpy/bin/python", None));
    candidates.into_iter().find(|p| p.is_file()).ok_or_else(|| {
        "reading FBX needs Blender as a Python module (bpy): run scripts/setup.sh (it makes \
         .venv-bpy) or set FACERET_BLENDER_PYTHON to a Python that imports bpy"
            .to_string()
    })
}

/// Runs the converter on `source`, writing `out`; Blender's output goes to `log`.
fn convert(python: &Path, source: &Path, out: &Path, log: &Path) -> Result<()> {
    let absolute = std::path::absolute(source).map_err(|e| Error::io(source, e))?;
    let log_file = File::create(log).map_err(|e| Error::io(log, e))?;
    let log_err = log_file.try_clone().map_err(|e| Error::io(log, e))?;
    let mut child = Command::new(python)
        .arg("-c")
        .arg(CONVERTER)
        .arg(&absolute)
        .arg(out)
        .stdin(Stdio::null())
        .stdout(log_file)
        .stderr(log_err)
        .spawn()
        .map_err(|e| {
            Error::format(
                source,
                format!("cannot run Blender's Python {} ({e})", python.display()),
            )
        })?;
    let deadline = Instant::now() + TIMEOUT;
    let status = loop {
        match child.try_wait().map_err(|e| Error::io(source, e))? {
            Some(status) => break status,
            None if Instant::now() > deadline => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(Error::format(
                    source,
                    format!("Blender did not convert it within {} s", TIMEOUT.as_secs()),
                ));
            }
            None => std::thread::sleep(Duration::from_millis(50)),
        }
    };
    if status.success() && out.is_file() {
        return Ok(());
    }
    let said = log_tail(log);
    // The converter's own one line names the file as it was given (absolute).
    let prefix = format!("error: {}: ", absolute.display());
    let message = match said.lines().rev().find_map(|l| l.strip_prefix(&prefix)) {
        Some(problem) => problem.to_string(),
        None => format!(
            "Blender's Python {} failed to convert it ({status}: {})",
            python.display(),
            said.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("no message")
        ),
    };
    Err(Error::format(source, message))
}

/// The last [`LOG_TAIL_BYTES`] of the log (lossy UTF-8), empty when it cannot be read.
fn log_tail(log: &Path) -> String {
    let mut text = Vec::new();
    if let Ok(mut file) = File::open(log) {
        let length = file.metadata().map(|m| m.len()).unwrap_or(0);
        let _ = file.seek(SeekFrom::Start(length.saturating_sub(LOG_TAIL_BYTES)));
        let _ = file.take(LOG_TAIL_BYTES).read_to_end(&mut text);
    }
    String::from_utf8_lossy(&text).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The key is the Python side's (`core/fbx.py`: `cache_key`): the converter, a zero byte and
    /// the file's bytes.
    #[test]
    fn the_cache_key_hashes_the_converter_and_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("head.fbx");
        std::fs::write(&file, b"Kaydara FBX Binary").unwrap();
        let mut whole = Sha256::new();
        whole.update(format!("{CONVERTER}\0Kaydara FBX Binary").as_bytes());
        let expected: String = whole
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(cache_key(&file).unwrap(), expected);
        std::fs::write(&file, b"Kaydara FBX Binary!").unwrap();
        assert_ne!(cache_key(&file).unwrap(), expected);
    }

    #[test]
    fn the_converter_is_the_trainers_script() {
        assert!(CONVERTER.contains("bpy.ops.wm.fbx_import"));
        assert!(CONVERTER.contains("export_morph=True"));
    }
}
