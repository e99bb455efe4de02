//! The avatar read for rewriting: its JSON as written, the bytes of its buffers and of the
//! images it gives by URI, and the whole file as faceret's reader places it.

use std::path::{Path, PathBuf};

use serde_json::Value;

use super::gltf_json::array;
use crate::error::{Error, Result};
use crate::files::{read_regular, MAX_FILE_BYTES};
use crate::io::uri::{read_uri, Wanted};
use crate::mesh::{GltfSource, Mesh};

const GLB_MAGIC: u32 = 0x4654_6C67;

const CHUNK_JSON: u32 = 0x4E4F_534A;

const CHUNK_BIN: u32 = 0x004E_4942;

/// A glTF file read for rewriting: its JSON as written, the bytes of its buffers and external
/// images, and the file as faceret's reader places it.
#[derive(Debug, Clone)]
pub struct Avatar {
    pub path: PathBuf,
    pub(super) json: Value,
    /// The bytes of each buffer (`None`: a buffer with no data, such as a meshopt fallback).
    pub(super) buffers: Vec<Option<Vec<u8>>>,
    /// Images given by URI: their bytes and MIME type, to embed.
    pub(super) images: Vec<Option<(Vec<u8>, String)>>,
    /// Files the avatar refers to (external buffers and images).
    files: Vec<PathBuf>,
    /// Every primitive of the scene as [`crate::io::gltf::load_gltf`] reads it.
    pub(super) placed: Mesh,
}

impl Avatar {
    /// Reads a `.glb` or `.gltf` (with its buffer and image files). The file is first read by
    /// [`crate::io::gltf::load_gltf`], so a malformed one gets the same error as anywhere else,
    /// and the face is found in what that reader makes of it.
    pub fn load(path: &Path) -> Result<Avatar> {
        let placed = crate::io::gltf::load_gltf(path, crate::io::DEFAULT_FPS)?
            .mesh
            .ok_or_else(|| Error::format(path, "the file holds no mesh"))?;
        let bytes = read_regular(path, MAX_FILE_BYTES)?;
        let (json, blob) = split_container(&bytes).map_err(|m| Error::format(path, m))?;
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let mut files = Vec::new();
        let mut buffers = Vec::new();
        for (i, b) in array(&json, "buffers").iter().enumerate() {
            let data = match b.get("uri").and_then(Value::as_str) {
                Some(uri) => {
                    // the reader above took this buffer: it is at least byteLength long
                    let length = b.get("byteLength").and_then(Value::as_u64).unwrap_or(0);
                    let wanted = Wanted::Exactly(usize::try_from(length).unwrap_or(usize::MAX));
                    let read = read_uri(uri, &dir, wanted)
                        .map_err(|m| Error::format(path, format!("buffer {i}: {m}")))?;
                    files.extend(read.file);
                    Some(read.bytes)
                }
                None if i == 0 && blob.is_some() => blob.clone(),
                None => None,
            };
            buffers.push(data);
        }
        let mut images = Vec::new();
        for (i, img) in array(&json, "images").iter().enumerate() {
            let embedded = match img.get("uri").and_then(Value::as_str) {
                Some(uri) => {
                    let read = read_uri(uri, &dir, Wanted::AtMost(MAX_FILE_BYTES))
                        .map_err(|m| Error::format(path, format!("image {i}: {m}")))?;
                    files.extend(read.file);
                    let data = read.bytes;
                    let mime = img
                        .get("mimeType")
                        .and_then(Value::as_str)
                        .map(str::to_string)
                        .or_else(|| data_uri_mime(uri))
                        .unwrap_or_else(|| mime_from_bytes(&data, uri));
                    Some((data, mime))
                }
                None => None,
            };
            images.push(embedded);
        }
        Ok(Avatar {
            path: path.to_path_buf(),
            json,
            buffers,
            images,
            files,
            placed,
        })
    }

    /// The external files the avatar refers to (its buffers and images), which a run reads.
    pub fn referenced_files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The glTF JSON as read.
    pub fn json(&self) -> &Value {
        &self.json
    }

    /// The whole file as faceret's reader places it.
    pub fn placed(&self) -> &Mesh {
        &self.placed
    }

    pub(super) fn context(&self) -> String {
        self.path.display().to_string()
    }

    pub(super) fn fail(&self, message: impl Into<String>) -> Error {
        Error::format(&self.path, message)
    }

    pub(super) fn source(&self, part: usize) -> Option<&GltfSource> {
        self.placed.parts.get(part).and_then(|p| p.gltf.as_ref())
    }
}

/// The JSON and binary chunk of a `.glb`, or the JSON of a `.gltf`.
fn split_container(bytes: &[u8]) -> std::result::Result<(Value, Option<Vec<u8>>), String> {
    let word = |at: usize| {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    if word(0) != Some(GLB_MAGIC) {
        let json = serde_json::from_slice(bytes).map_err(|e| format!("not glTF JSON: {e}"))?;
        return Ok((json, None));
    }
    let mut at = 12;
    let mut json = None;
    let mut blob = None;
    while let (Some(len), Some(kind)) = (word(at), word(at + 4)) {
        let start = at + 8;
        let end = start
            .checked_add(len as usize)
            .filter(|&e| e <= bytes.len())
            .ok_or("a GLB chunk runs past the end of the file")?;
        match kind {
            CHUNK_JSON if json.is_none() => {
                json = Some(
                    serde_json::from_slice(&bytes[start..end])
                        .map_err(|e| format!("the JSON chunk is not JSON: {e}"))?,
                )
            }
            CHUNK_BIN if blob.is_none() => blob = Some(bytes[start..end].to_vec()),
            _ => {}
        }
        at = end;
    }
    Ok((json.ok_or("the GLB has no JSON chunk")?, blob))
}

fn data_uri_mime(uri: &str) -> Option<String> {
    let rest = uri.strip_prefix("data:")?;
    let mime = rest.split([';', ',']).next()?;
    (!mime.is_empty() && mime.starts_with("image/")).then(|| mime.to_string())
}

fn mime_from_bytes(data: &[u8], uri: &str) -> String {
    if data.starts_with(b"\x89PNG") {
        "image/png".into()
    } else if data.starts_with(&[0xFF, 0xD8]) {
        "image/jpeg".into()
    } else if data.len() > 12 && &data[8..12] == b"WEBP" {
        "image/webp".into()
    } else if data.starts_with(b"\xABKTX 20") {
        "image/ktx2".into()
    } else if uri.to_ascii_lowercase().ends_with(".png") {
        "image/png".into()
    } else {
        "image/jpeg".into()
    }
}
