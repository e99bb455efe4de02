//! The binary glTF container: the binary chunk with one buffer view per accessor
//! ([`Builder`]), and the 12-byte header with the JSON and BIN chunks ([`assemble`]).

use serde_json::{json, Map, Value};

use crate::error::{Error, Result};

/// Context used in errors from [`glb_bytes`], which has no file name.
pub(super) const CONTEXT: &str = "glTF output";

const FLOAT: u32 = 5126;

const UNSIGNED_INT: u32 = 5125;

const ARRAY_BUFFER: u32 = 34962;

const ELEMENT_ARRAY_BUFFER: u32 = 34963;

const GLB_MAGIC: u32 = 0x4654_6C67; // "glTF"

const GLB_VERSION: u32 = 2;

const CHUNK_JSON: u32 = 0x4E4F_534A; // "JSON"

const CHUNK_BIN: u32 = 0x004E_4942; // "BIN\0"

/// The binary chunk with its buffer views and accessors, one view per accessor.
#[derive(Default)]
pub(super) struct Builder {
    pub(super) bin: Vec<u8>,
    pub(super) buffer_views: Vec<Value>,
    pub(super) accessors: Vec<Value>,
}

impl Builder {
    /// Appends 4-byte words as a new buffer view; returns its index.
    fn view(&mut self, words: impl Iterator<Item = [u8; 4]>, target: Option<u32>) -> Result<usize> {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend(words.flatten());
        let length = self.bin.len() - offset;
        if self.bin.len() > u32::MAX as usize {
            return Err(too_big());
        }
        let mut view = Map::new();
        view.insert("buffer".into(), json!(0));
        view.insert("byteOffset".into(), json!(offset));
        view.insert("byteLength".into(), json!(length));
        if let Some(target) = target {
            view.insert("target".into(), json!(target));
        }
        self.buffer_views.push(Value::Object(view));
        Ok(self.buffer_views.len() - 1)
    }

    fn accessor(&mut self, accessor: Value) -> usize {
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    /// A `VEC3` float vertex attribute, with `min`/`max` when `bounds`.
    pub(super) fn vec3(&mut self, data: &[[f32; 3]], bounds: bool) -> Result<usize> {
        let view = self.view(
            data.iter().flatten().map(|c| c.to_le_bytes()),
            Some(ARRAY_BUFFER),
        )?;
        let mut accessor = json!({
            "bufferView": view,
            "componentType": FLOAT,
            "count": data.len(),
            "type": "VEC3",
        });
        if bounds {
            let mut min = [f32::INFINITY; 3];
            let mut max = [f32::NEG_INFINITY; 3];
            for p in data {
                for k in 0..3 {
                    min[k] = min[k].min(p[k]);
                    max[k] = max[k].max(p[k]);
                }
            }
            accessor["min"] = json!(min);
            accessor["max"] = json!(max);
        }
        Ok(self.accessor(accessor))
    }

    /// A `SCALAR` float accessor (animation data), with `min`/`max` when `bounds`.
    pub(super) fn scalars(&mut self, data: &[f32], bounds: bool) -> Result<usize> {
        let view = self.view(data.iter().map(|c| c.to_le_bytes()), None)?;
        let mut accessor = json!({
            "bufferView": view,
            "componentType": FLOAT,
            "count": data.len(),
            "type": "SCALAR",
        });
        if bounds {
            let min = data.iter().copied().fold(f32::INFINITY, f32::min);
            let max = data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            accessor["min"] = json!([min]);
            accessor["max"] = json!([max]);
        }
        Ok(self.accessor(accessor))
    }

    /// Triangle indices as `u32`.
    pub(super) fn indices(&mut self, triangles: &[[u32; 3]]) -> Result<usize> {
        let view = self.view(
            triangles.iter().flatten().map(|i| i.to_le_bytes()),
            Some(ELEMENT_ARRAY_BUFFER),
        )?;
        Ok(self.accessor(json!({
            "bufferView": view,
            "componentType": UNSIGNED_INT,
            "count": triangles.len() * 3,
            "type": "SCALAR",
        })))
    }
}

fn too_big() -> Error {
    Error::invalid(
        CONTEXT,
        "the data exceeds the 4 GiB a binary glTF file can hold",
    )
}

/// The GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk padded with
/// zeros, both to 4 bytes.
pub(crate) fn assemble(mut json: Vec<u8>, mut bin: Vec<u8>, context: &str) -> Result<Vec<u8>> {
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let total32 = u32::try_from(total).map_err(|_| {
        Error::invalid(
            context,
            format!("{total} bytes exceed the 4 GiB a binary glTF file can hold"),
        )
    })?;
    let mut out = Vec::with_capacity(total);
    for word in [GLB_MAGIC, GLB_VERSION, total32] {
        out.extend_from_slice(&word.to_le_bytes());
    }
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin);
    Ok(out)
}
