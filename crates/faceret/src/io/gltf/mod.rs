//! glTF 2.0 (`.gltf` with `.bin` files or data URIs, and `.glb`) → one [`Mesh`](crate::Mesh)
//! with morph targets, plus morph-weight [`Animation`](crate::Animation)s.
//!
//! The `gltf` crate parses the JSON once `document` has checked it; `data` loads the buffers
//! (safely: see there) and decodes `EXT_meshopt_compression`; we read the accessors ourselves
//! (`accessors`), then the meshes (`mesh`) and the animations (`animation`).
//! `KHR_mesh_quantization` needs nothing more: its attributes are integer accessors, decoded as
//! the spec says, and the node transforms glTF-Transform or gltfpack add put them back in
//! place. Extensions about looks (texture formats such as `EXT_texture_webp`, materials,
//! lights, VRM data) are ignored even where required; Draco and `KHR_meshopt_compression`
//! geometry is refused by name.
//!
//! The `gltf` crate's reader asserts on accessor layouts it does not expect (a `VEC2` position,
//! a float index buffer, a count of zero) and its validation indexes accessors before checking
//! them, so a malformed file could panic. Here every layout, count and byte range is checked
//! first, every decoded value is counted against the file's budget, and a bad file is an
//! [`Error`] naming it.

mod accessors;
mod animation;
mod data;
mod document;
mod mesh;

use std::path::Path;

use accessors::{decode_float, read_components};
use animation::load_animation;
use data::Fallible;
pub use data::{BUDGET_FLOOR_VALUES, BUDGET_VALUES_PER_BYTE};
use document::open;
use mesh::build_mesh;

use crate::error::{Error, Result};
use crate::io::Scene;

/// Loads the default scene (or the first, or every root node when the file has no scene).
///
/// Every node with a mesh contributes its triangle primitives (`TRIANGLES`, and strips and
/// fans converted; points and lines are skipped), positions placed by the node's world
/// transform (a skinned mesh: by its bind pose, see [`GltfSource::transform`](crate::mesh::GltfSource::transform); skinning itself
/// is not evaluated), one [`Part`](crate::Part) per primitive named `meshName#primitiveIndex`
/// with its [`GltfSource`](crate::mesh::GltfSource). Morph targets keep position deltas only (turned by the same transform's
/// linear part), are named by `mesh.extras.targetNames` (else `target{i}`) and are merged by
/// name across meshes, zero where a primitive lacks one.
///
/// Each glTF animation with morph `weights` channels becomes one [`Animation`](crate::Animation) sampled at
/// `fps` from t = 0 to its last key; translation, rotation and scale channels are ignored
/// (faceret retargets deformation, not rigid head motion).
pub fn load_gltf(path: &Path, fps: f32) -> Result<Scene> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::invalid(
            path.display().to_string(),
            format!("the sampling rate must be positive, not {fps}"),
        ));
    }
    let bytes = read_regular_file(path)?;
    let (document, data) = open(&bytes, path).map_err(|m| Error::format(path, m))?;
    drop(bytes);
    let mesh = build_mesh(&document, &data).map_err(|m| Error::format(path, m))?;
    mesh.validate(&path.display().to_string())?;
    let animations = document
        .animations()
        .map(|a| load_animation(&a, &data, fps))
        .filter_map(|a| a.transpose())
        .collect::<Fallible<Vec<_>>>()
        .map_err(|m| Error::format(path, m))?;
    Ok(Scene {
        mesh: Some(mesh),
        animations,
    })
}

/// The values of the accessors `indices` of the glTF file at `path`, each flattened to
/// `count × components` floats, read as [`load_gltf`] reads geometry (meshopt views decoded,
/// normalised integers mapped, sparse values applied, every range checked): for rewriting
/// parts of a file ([`crate::output::into`] extends the avatar's own weight animations).
pub(crate) fn accessor_floats(path: &Path, indices: &[usize]) -> Result<Vec<Vec<f32>>> {
    let bytes = read_regular_file(path)?;
    let (document, data) = open(&bytes, path).map_err(|m| Error::format(path, m))?;
    indices
        .iter()
        .map(|&i| {
            let accessor = document
                .accessors()
                .nth(i)
                .ok_or_else(|| format!("accessor {i} does not exist"))?;
            let (kind, normalized) = (accessor.data_type(), accessor.normalized());
            read_components(&accessor, &data, |b| decode_float(kind, normalized, b))
        })
        .collect::<Fallible<Vec<_>>>()
        .map_err(|m| Error::format(path, m))
}

/// A FIFO or device named `x.glb` would block or never end.
fn read_regular_file(path: &Path) -> Result<Vec<u8>> {
    crate::files::read_regular(path, crate::files::MAX_FILE_BYTES)
}
