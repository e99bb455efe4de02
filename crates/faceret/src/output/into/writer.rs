//! The output file: the avatar's buffers merged into one binary chunk (buffer views shifted to
//! match, images given by URI embedded), new data appended to it as accessors, and the
//! binary glTF encoded.

use serde_json::{json, Map, Value};

use super::avatar::Avatar;
use super::gltf_json::{array, push};
use crate::error::{Error, Result};

const FLOAT: u64 = 5126;

const ARRAY_BUFFER: u64 = 34962;

/// Appends binary data and accessors to the rewritten file.
pub(super) struct Writer<'a> {
    pub(super) json: &'a mut Value,
    pub(super) bin: &'a mut Vec<u8>,
}

impl Writer<'_> {
    pub(super) fn view(
        &mut self,
        bytes: impl Iterator<Item = u8>,
        target: Option<u64>,
    ) -> Result<usize> {
        align(self.bin, 16);
        let offset = self.bin.len();
        self.bin.extend(bytes);
        if self.bin.len() > u32::MAX as usize {
            return Err(Error::invalid("glTF output", "the file would exceed 4 GiB"));
        }
        let mut v =
            json!({ "buffer": 0, "byteOffset": offset, "byteLength": self.bin.len() - offset });
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        Ok(push(self.json, "bufferViews", v))
    }

    pub(super) fn vec3(&mut self, data: &[[f32; 3]], bounds: bool) -> Result<usize> {
        let view = self.view(
            data.iter().flatten().flat_map(|c| c.to_le_bytes()),
            Some(ARRAY_BUFFER),
        )?;
        let mut a = json!({ "bufferView": view, "componentType": FLOAT, "count": data.len(), "type": "VEC3" });
        if bounds {
            let (lo, hi) = bounds3(data);
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        Ok(push(self.json, "accessors", a))
    }

    /// A VEC3 accessor of zeros with no buffer view (the spec's zero initialisation).
    pub(super) fn zeros(&mut self, count: usize, bounds: bool) -> usize {
        let mut a = json!({ "componentType": FLOAT, "count": count.max(1), "type": "VEC3" });
        if bounds {
            a["min"] = json!([0.0, 0.0, 0.0]);
            a["max"] = json!([0.0, 0.0, 0.0]);
        }
        push(self.json, "accessors", a)
    }

    pub(super) fn scalars(&mut self, data: &[f32], bounds: bool) -> Result<usize> {
        let view = self.view(data.iter().flat_map(|c| c.to_le_bytes()), None)?;
        let mut a = json!({ "bufferView": view, "componentType": FLOAT, "count": data.len(), "type": "SCALAR" });
        if bounds {
            let lo = data.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            a["min"] = json!([lo]);
            a["max"] = json!([hi]);
        }
        Ok(push(self.json, "accessors", a))
    }
}

/// Puts every buffer with data into `bin` (buffer 0 of the output) and images given by URI
/// into buffer views; buffers without data move behind it.
pub(super) fn merge_buffers(avatar: &Avatar, json: &mut Value, bin: &mut Vec<u8>) -> Result<()> {
    let map = concat_buffers(avatar, json, bin);
    if let Some(Value::Array(views)) = json.get_mut("bufferViews") {
        for view in views.iter_mut() {
            remap_view(view, &map);
            if let Some(ext) = view
                .get_mut("extensions")
                .and_then(|e| e.get_mut("EXT_meshopt_compression"))
            {
                remap_view(ext, &map);
            }
        }
    }
    embed_images(avatar, json, bin);
    if bin.len() > u32::MAX as usize {
        return Err(Error::invalid(
            avatar.context(),
            "the merged buffers exceed 4 GiB",
        ));
    }
    Ok(())
}

/// Appends each buffer with data to `bin` (at a 16-byte boundary) and writes the output's
/// `buffers`: the merged one (the first such buffer's entry, without its URI), then those
/// without data. Returns, per old buffer, its new index and byte shift.
fn concat_buffers(avatar: &Avatar, json: &mut Value, bin: &mut Vec<u8>) -> Vec<(usize, usize)> {
    let old = array(&avatar.json, "buffers");
    let mut map = Vec::with_capacity(old.len());
    let mut kept: Vec<Value> = Vec::new();
    let mut first: Option<Value> = None;
    for (i, b) in old.iter().enumerate() {
        match &avatar.buffers[i] {
            Some(data) => {
                align(bin, 16);
                map.push((0usize, bin.len()));
                bin.extend_from_slice(data);
                if first.is_none() {
                    first = Some(b.clone());
                }
            }
            None => {
                kept.push(b.clone());
                map.push((kept.len(), 0));
            }
        }
    }
    let mut merged = match first {
        Some(Value::Object(o)) => o,
        _ => Map::new(),
    };
    merged.remove("uri");
    let mut buffers = vec![Value::Object(merged)];
    buffers.extend(kept);
    json["buffers"] = Value::Array(buffers);
    map
}

/// Points a buffer view (or its meshopt extension) at its buffer's new index and shift.
fn remap_view(view: &mut Value, map: &[(usize, usize)]) {
    let index = view.get("buffer").and_then(Value::as_u64).unwrap_or(0) as usize;
    if let Some(&(new, shift)) = map.get(index) {
        let offset = view.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize;
        view["buffer"] = json!(new);
        if shift > 0 || view.get("byteOffset").is_some() {
            view["byteOffset"] = json!(offset + shift);
        }
    }
}

/// Moves images given by URI into buffer views of `bin`, with their MIME types.
fn embed_images(avatar: &Avatar, json: &mut Value, bin: &mut Vec<u8>) {
    for (i, embedded) in avatar.images.iter().enumerate() {
        let Some((data, mime)) = embedded else {
            continue;
        };
        align(bin, 16);
        let offset = bin.len();
        bin.extend_from_slice(data);
        let view = push(
            json,
            "bufferViews",
            json!({ "buffer": 0, "byteOffset": offset, "byteLength": data.len() }),
        );
        let image = &mut json["images"][i];
        if let Value::Object(o) = image {
            o.remove("uri");
            o.insert("bufferView".into(), json!(view));
            o.insert("mimeType".into(), json!(mime));
        }
    }
}

/// The `.glb` of `json` and its binary chunk `bin` (buffer 0, whose length is set here).
pub(super) fn encode_glb(json: &mut Value, bin: Vec<u8>, ctx: &str) -> Result<Vec<u8>> {
    let bin_len = bin.len();
    if let Some(Value::Object(b0)) = json.get_mut("buffers").and_then(|b| b.get_mut(0)) {
        b0.insert("byteLength".into(), json!(bin_len));
    }
    let text = serde_json::to_vec(json)
        .map_err(|e| Error::invalid(ctx, format!("cannot encode the glTF JSON: {e}")))?;
    crate::io::gltf_write::assemble(text, bin, ctx)
}

fn align(bin: &mut Vec<u8>, to: usize) {
    while bin.len() % to != 0 {
        bin.push(0);
    }
}

fn bounds3(data: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in data {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if data.is_empty() {
        ([0.0; 3], [0.0; 3])
    } else {
        (lo, hi)
    }
}
