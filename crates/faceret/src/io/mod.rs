//! File I/O: every loader turns a file into [`Mesh`]es and [`Animation`]s, or an [`Error`]
//! that names the file and the problem.

pub mod gltf;
mod gltf_data;
pub mod gltf_write;
pub mod livelink;
pub mod obj;
pub mod objseq;
pub mod region;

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

/// Loads any supported file by its extension: `.obj`, `.gltf`, `.glb`, `.csv` (Live Link Face),
/// or a folder of `.obj` frames. glTF animations are sampled at `fps`.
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
        Some("csv") => Ok(Scene {
            mesh: None,
            animations: vec![livelink::load_livelink_csv(path)?],
        }),
        _ => Err(Error::format(
            path,
            "unknown file type (expected .obj, .gltf, .glb, .csv or a folder of .obj frames)",
        )),
    }
}

/// Loads a mesh from an OBJ or glTF/GLB file (the first frame of an OBJ sequence folder).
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
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| Error::format(path, "not a file path"))?;
    let tmp = dir.join(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}
