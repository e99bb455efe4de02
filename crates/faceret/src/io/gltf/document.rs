//! The glTF document, checked before the `gltf` crate reads into it (its reader asserts on
//! layouts it does not expect, its validation indexes accessors before checking them): the
//! GLB header, position and index accessors, the whole document's references, and the
//! required extensions faceret cannot decode refused by name. Then the buffers are loaded
//! ([`super::data`]).

use std::path::Path;

use gltf::{Document, Semantic};

use super::data::{Bytes, Fallible};

/// Required extensions that change geometry and that faceret cannot decode, with what to do.
const UNSUPPORTED_GEOMETRY: &[(&str, &str)] = &[
    (
        "KHR_draco_mesh_compression",
        "Draco-compressed geometry is not supported: re-encode the file with meshopt \
         (`npx @gltf-transform/cli meshopt in.glb out.glb`), which faceret reads",
    ),
    (
        "KHR_meshopt_compression",
        "KHR_meshopt_compression is not supported yet (EXT_meshopt_compression is)",
    ),
];

pub(super) fn open(bytes: &[u8], path: &Path) -> Fallible<(Document, Bytes)> {
    check_glb_header(bytes)?;
    let gltf::Gltf { document, blob } =
        gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| e.to_string())?;
    check_position_indices(document.as_json())?;
    validate(document.as_json())?;
    check_required_extensions(document.as_json())?;
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let data = Bytes::load(&document, blob, folder, bytes.len() as u64)?;
    Ok((document, data))
}

/// The `gltf` crate subtracts 12 from the GLB header's length without checking it.
fn check_glb_header(bytes: &[u8]) -> Fallible<()> {
    if !bytes.starts_with(b"glTF") {
        return Ok(());
    }
    let length = bytes
        .get(8..12)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
    match length {
        Some(n) if (12..=bytes.len()).contains(&n) => Ok(()),
        _ => Err("the GLB header is truncated or its length is wrong".into()),
    }
}

/// The `gltf` crate's validation looks up each primitive's POSITION accessor before it checks
/// that the index exists.
fn check_position_indices(root: &gltf::json::Root) -> Fallible<()> {
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let key = gltf::json::validation::Checked::Valid(Semantic::Positions);
            if let Some(index) = primitive.attributes.get(&key) {
                if index.value() >= accessors {
                    return Err(format!(
                        "meshes[{m}].primitives[{p}] POSITION refers to accessor {} of {accessors}",
                        index.value()
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Top-level arrays faceret never reads: problems inside them (a WebP texture without a
/// fallback `source`, a material extension) must not block the geometry.
const UNREAD: &[&str] = &["textures", "images", "samplers", "materials", "cameras"];

/// Problems named in an "invalid glTF" error before the rest are only counted: a file with a
/// problem in each of its hundreds of accessors still gets a line one can read.
const PROBLEMS_SHOWN: usize = 3;

/// The glTF spec's checks, plus the channel targets the `gltf` crate forgets to check (it
/// unwraps them later), less four: POSITION `min`/`max` are required but unused here, and
/// some exporters omit them; an accessor without `bufferView` (glTF 2.0 allows it: its
/// elements are zeros, and sparse values go over those; the crate refuses it, gltf-rs issue
/// 346, and Ready Player Me writes its eyes' morph targets so); problems inside the [`UNREAD`]
/// arrays (references to them from meshes are still checked: a primitive's material is looked
/// up); and the crate's list of the extensions it implements, which says nothing about what
/// faceret needs (see [`check_required_extensions`]).
fn validate(root: &gltf::json::Root) -> Fallible<()> {
    use gltf::json::validation::{Error as Problem, Validate};
    use gltf::json::Path as JsonPath;
    let mut errors = Vec::new();
    let mut report = |path: &dyn Fn() -> JsonPath, error: Problem| {
        let path = path().to_string();
        let bounds =
            path.contains("[\"POSITION\"]") && (path.ends_with(".min") || path.ends_with(".max"));
        let zeros = is_accessor_field(&path, "bufferView") && error == Problem::Missing;
        let extension = path.starts_with("extensionsRequired") && error == Problem::Unsupported;
        let unread = UNREAD.iter().any(|top| {
            path.strip_prefix(top)
                .is_some_and(|rest| rest.starts_with('['))
        });
        if !(extension || unread || zeros || bounds && error == Problem::Missing) {
            errors.push(format!("{path}: {error}"));
        }
    };
    root.validate(root, JsonPath::new, &mut report);
    for (a, animation) in root.animations.iter().enumerate() {
        for (c, channel) in animation.channels.iter().enumerate() {
            let path = || {
                JsonPath::new()
                    .field("animations")
                    .index(a)
                    .field("channels")
                    .index(c)
                    .field("target")
            };
            channel.target.validate(root, path, &mut report);
        }
    }
    match errors.len() {
        0 => Ok(()),
        n if n <= PROBLEMS_SHOWN => Err(format!("invalid glTF: {}", errors.join("; "))),
        n => Err(format!(
            "invalid glTF: {}; and {} more problems",
            errors[..PROBLEMS_SHOWN].join("; "),
            n - PROBLEMS_SHOWN
        )),
    }
}

/// `accessors[N].FIELD`: a field of an accessor itself (not of its `sparse` object).
fn is_accessor_field(path: &str, field: &str) -> bool {
    path.strip_prefix("accessors[")
        .and_then(|rest| rest.split_once("]."))
        .is_some_and(|(index, rest)| index.bytes().all(|b| b.is_ascii_digit()) && rest == field)
}

fn check_required_extensions(root: &gltf::json::Root) -> Fallible<()> {
    for required in &root.extensions_required {
        if let Some((_, why)) = UNSUPPORTED_GEOMETRY.iter().find(|(n, _)| n == required) {
            return Err(format!("requires {required}: {why}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    //! Helpers only; whole files are built and loaded in `tests/io_gltf.rs`.
    use super::*;

    #[test]
    fn percent_decoding_and_glb_headers() {
        use super::super::data::percent_decode;
        assert_eq!(percent_decode("a%20b%zz%4"), b"a b%zz%4");
        assert_eq!(percent_decode("%+1"), b"%+1");
        assert!(check_glb_header(b"{}").is_ok());
        assert!(check_glb_header(b"glTF\x02\0\0\0\x0c\0\0\0").is_ok());
        assert!(check_glb_header(b"glTF\x02\0\0\0\x0b\0\0\0").is_err());
        assert!(check_glb_header(b"glTF\x02\0").is_err());
    }
}
