//! File I/O: every loader turns a file into [`Mesh`]es and [`Animation`]s, or an [`Error`]
//! that names the file and the problem.

pub mod fbx;
pub mod gltf;
pub mod gltf_write;
pub mod livelink;
pub mod livelink_udp;
pub mod obj;
pub mod objseq;
pub mod region;
pub mod uri;

use std::path::Path;

use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// Frame rate used to sample glTF animations when the caller has no preference.
pub const DEFAULT_FPS: f32 = 30.0;

/// What one file holds: a mesh (absent for curve-only files such as Live Link Face CSV) and
/// any animations.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub mesh: Option<Mesh>,
    pub animations: Vec<Animation>,
}

/// Loads any supported file by its extension: `.obj`, `.gltf`, `.glb`, `.fbx` (converted to a
/// GLB through Blender: [`fbx`]), `.csv` (Live Link Face), or a folder of `.obj` frames. glTF
/// animations are sampled at `fps`.
pub fn load_scene(path: &Path, fps: f32) -> Result<Scene> {
    if path.is_dir() {
        return objseq::load_obj_sequence(path);
    }
    match extension(path).as_deref() {
        Some("obj") => Ok(Scene {
            mesh: Some(obj::load_obj(path)?),
            animations: Vec::new(),
        }),
        Some("gltf") | Some("glb") => gltf::load_gltf(path, fps),
        Some("fbx") => gltf::load_gltf(&fbx::glb_of_fbx(path)?, fps)
            .map_err(|e| e.context(format!("{} (converted by Blender)", path.display()))),
        Some("csv") => Ok(Scene {
            mesh: None,
            animations: vec![livelink::load_livelink_csv(path)?],
        }),
        _ => Err(Error::format(
            path,
            "unknown file type (expected .obj, .gltf, .glb, .fbx, .csv or a folder of .obj frames)",
        )),
    }
}

/// The glTF file to read for `path`: an FBX's conversion ([`fbx::glb_of_fbx`]), else `path`
/// itself. For readers of glTF only, such as [`crate::output::into::Avatar`].
pub fn gltf_file(path: &Path) -> Result<std::path::PathBuf> {
    match extension(path).as_deref() {
        Some("fbx") => fbx::glb_of_fbx(path),
        _ => Ok(path.to_path_buf()),
    }
}

/// Loads a mesh from an OBJ, glTF/GLB or FBX file (the first frame of an OBJ sequence folder).
pub fn load_mesh(path: &Path) -> Result<Mesh> {
    load_scene(path, DEFAULT_FPS)?
        .mesh
        .ok_or_else(|| Error::format(path, "the file holds no mesh"))
}

pub(crate) fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// reader never sees half a file and a failed write leaves the old file in place.
///
/// Only a regular file (or nothing) is replaced: a symlink, device, FIFO or folder at `path` is
/// an error, since the rename would put a regular file in its place (`-o /dev/stdout` run as
/// root would otherwise replace the device node). The temporary file's name is short and fixed
/// in length (`.faceret-PID-N.tmp`), so output names up to the file-name limit work; it is
/// created exclusively, never over an existing file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |f| {
        use std::io::Write;
        f.write_all(bytes)
    })
}

/// [`write_atomic`] for output written in pieces: `fill` writes the file's contents into the
/// temporary file (buffered), which is then synced and renamed over `path`.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<()> {
    check_replaceable(path)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let (tmp, file) = create_temporary(&dir).map_err(|e| Error::io(path, e))?;
    let write = || -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(file);
        fill(&mut out)?;
        let file = out.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// Refuses a path whose current entry is not a regular file (absent is fine).
pub fn check_replaceable(path: &Path) -> Result<()> {
    if path.file_name().is_none() {
        return Err(Error::format(path, "not a file path"));
    }
    match std::fs::symlink_metadata(path) {
        Ok(meta) if !meta.file_type().is_file() => {
            let what = if meta.file_type().is_symlink() {
                "a symbolic link"
            } else if meta.is_dir() {
                "a folder"
            } else {
                "a device, FIFO or socket"
            };
            Err(Error::format(
                path,
                format!(
                    "is {what}, not a regular file: faceret writes through a temporary file and \
                     a rename, which would replace it; write to a regular file path instead"
                ),
            ))
        }
        _ => Ok(()),
    }
}

/// A new, empty temporary file in `dir` with a short name, created exclusively.
fn create_temporary(dir: &Path) -> std::io::Result<(std::path::PathBuf, std::fs::File)> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut last = None;
    for _ in 0..1000 {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!(".faceret-{}-{n}.tmp", std::process::id()));
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
        {
            Ok(file) => return Ok((tmp, file)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some(e),
            Err(e) => return Err(e),
        }
    }
    Err(last.unwrap_or_else(|| std::io::Error::other("no free temporary file name")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only checks (nothing is written): device nodes and the symlinks to them are refused.
    #[cfg(unix)]
    #[test]
    fn device_nodes_and_symlinks_are_not_replaceable() {
        for p in ["/dev/null", "/dev/stdout"] {
            let e = check_replaceable(Path::new(p)).unwrap_err().to_string();
            assert!(e.contains("not a regular file"), "{p}: {e}");
        }
        let dir = tempfile::tempdir().unwrap();
        assert!(check_replaceable(&dir.path().join("new.glb")).is_ok());
        assert!(check_replaceable(dir.path()).is_err());
        let file = dir.path().join("old.glb");
        std::fs::write(&file, b"x").unwrap();
        assert!(check_replaceable(&file).is_ok());
    }

    #[test]
    fn atomic_writes_leave_no_temporary_and_work_at_the_name_limit() {
        let dir = tempfile::tempdir().unwrap();
        let long = dir.path().join("y".repeat(255));
        write_atomic(&long, b"one").unwrap();
        write_atomic(&long, b"two").unwrap();
        assert_eq!(std::fs::read(&long).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
