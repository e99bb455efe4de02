//! The bytes behind a glTF document, read safely: its buffers (the GLB chunk, `data:` URIs and
//! files inside the glTF's own folder), its `EXT_meshopt_compression` buffer views decoded,
//! and a budget that every decoded value is counted against.
//!
//! A glTF file is a small JSON document pointing at data, so a crafted one can point anywhere
//! (`/dev/zero`, a FIFO, `../../secret`) or reuse one accessor in thousands of primitives and
//! make a reader decode gigabytes from kilobytes. Here a buffer URI must be a `data:` URI or a
//! relative path that stays inside the glTF's folder and names a regular file at least
//! `byteLength` long, of which exactly `byteLength` bytes are read ([`crate::io::uri`], the
//! resolver `--into` uses too). Every value decoded from
//! the buffers (accessor elements, meshopt output, the merged mesh, sampled animation) is
//! charged to a [`Budget`] of [`BUDGET_FLOOR_VALUES`] plus [`BUDGET_VALUES_PER_BYTE`] values per
//! byte of the file and its buffer files, so memory stays proportional to what is on disk.
//! `python/faceret_train/core/gltf.py` charges the same counts with the same limit.

use std::cell::Cell;
use std::collections::HashMap;
use std::path::Path;

use gltf::Document;
use serde::Deserialize;

use crate::io::uri;
// The gltf reader's tests decode with it.
#[cfg(test)]
pub(crate) use crate::io::uri::percent_decode;

/// Problems found below the file level; the caller adds the path.
pub(crate) type Fallible<T> = std::result::Result<T, String>;

/// Decoded values (4-byte scalars) every file may use, however small it is.
pub const BUDGET_FLOOR_VALUES: u64 = 1 << 25;
/// Further decoded values allowed per byte of the file and its buffer files. Plain float data
/// decodes to about a quarter of a value per byte; quantised, meshopt-compressed and sparse
/// data to more, up to some tens for mostly-zero morph targets.
pub const BUDGET_VALUES_PER_BYTE: u64 = 16;

/// Decoded values charged so far against the limit.
#[derive(Debug)]
pub(crate) struct Budget {
    real_bytes: u64,
    limit: u64,
    used: Cell<u64>,
}

impl Budget {
    pub(crate) fn new(real_bytes: u64) -> Self {
        Budget {
            real_bytes,
            limit: BUDGET_FLOOR_VALUES
                .saturating_add(real_bytes.saturating_mul(BUDGET_VALUES_PER_BYTE)),
            used: Cell::new(0),
        }
    }

    /// Counts `values` more decoded values, or fails (naming `what`) past the limit.
    pub(crate) fn charge(&self, values: usize, what: impl FnOnce() -> String) -> Fallible<()> {
        let used = self.used.get().saturating_add(values as u64);
        if used > self.limit {
            return Err(format!(
                "{} would take the decoded data past {} million values, the limit for a file of \
                 {} bytes ({} million + {} per byte): accessors reused over and over, or a \
                 crafted file",
                what(),
                self.limit / 1_000_000,
                self.real_bytes,
                BUDGET_FLOOR_VALUES / 1_000_000,
                BUDGET_VALUES_PER_BYTE
            ));
        }
        self.used.set(used);
        Ok(())
    }
}

/// The buffers' bytes, the decoded meshopt views and the budget.
pub(crate) struct Bytes {
    buffers: Vec<Vec<u8>>,
    decoded_views: HashMap<usize, Vec<u8>>,
    pub(crate) budget: Budget,
}

impl Bytes {
    /// Loads every buffer of `document` (`blob` is the GLB binary chunk; `file_bytes` the size
    /// of the glTF/GLB file itself, for the budget) and decodes its meshopt views.
    pub(crate) fn load(
        document: &Document,
        mut blob: Option<Vec<u8>>,
        folder: &Path,
        file_bytes: u64,
    ) -> Fallible<Bytes> {
        let mut buffers = Vec::with_capacity(document.buffers().len());
        let mut real_bytes = file_bytes;
        for buffer in document.buffers() {
            let (data, external) = load_buffer(&buffer, &mut blob, folder)
                .map_err(|m| format!("buffer {}: {m}", buffer.index()))?;
            real_bytes = real_bytes.saturating_add(external);
            buffers.push(data);
        }
        let mut bytes = Bytes {
            buffers,
            decoded_views: HashMap::new(),
            budget: Budget::new(real_bytes),
        };
        for view in document.views() {
            if let Some(decoded) = decode_meshopt_view(&view, &bytes)
                .map_err(|m| format!("buffer view {}: {m}", view.index()))?
            {
                bytes.decoded_views.insert(view.index(), decoded);
            }
        }
        Ok(bytes)
    }

    /// The bytes of a buffer view (decoded, for a meshopt view), if they lie inside its buffer.
    pub(crate) fn view(&self, view: &gltf::buffer::View) -> Option<&[u8]> {
        if let Some(decoded) = self.decoded_views.get(&view.index()) {
            return Some(decoded);
        }
        let end = view.offset().checked_add(view.length())?;
        self.buffers
            .get(view.buffer().index())?
            .get(view.offset()..end)
    }
}

// ---------------------------------------------------------------------------------------------
// Buffers
// ---------------------------------------------------------------------------------------------

/// A buffer's first `byteLength` bytes, and how many of them came from a file beside the glTF.
/// URIs are resolved by [`crate::io::uri`], the resolver `--into` copies with.
fn load_buffer(
    buffer: &gltf::Buffer,
    blob: &mut Option<Vec<u8>>,
    folder: &Path,
) -> Fallible<(Vec<u8>, u64)> {
    let length = buffer.length();
    let (mut data, external) = match buffer.source() {
        gltf::buffer::Source::Bin => match blob.take() {
            Some(data) => (data, 0),
            // gltfpack and glTF-Transform leave the uncompressed "fallback" buffer of
            // EXT_meshopt_compression without data: only decoded views refer to it.
            None if is_meshopt_fallback(buffer) => return Ok((Vec::new(), 0)),
            None => return Err("no uri and no GLB binary chunk to hold its data".into()),
        },
        gltf::buffer::Source::Uri(uri) => {
            let read = uri::read_uri(uri, folder, uri::Wanted::Exactly(length))?;
            let external = if read.file.is_some() {
                read.bytes.len() as u64
            } else {
                0
            };
            (read.bytes, external)
        }
    };
    if data.len() < length {
        return Err(format!(
            "holds {} bytes, its byteLength says {length}",
            data.len()
        ));
    }
    data.truncate(length);
    Ok((data, external))
}

fn is_meshopt_fallback(buffer: &gltf::Buffer) -> bool {
    buffer
        .extension_value("EXT_meshopt_compression")
        .and_then(|e| e.get("fallback"))
        .and_then(serde_json::Value::as_bool)
        .unwrap_or(false)
}

// ---------------------------------------------------------------------------------------------
// EXT_meshopt_compression
// ---------------------------------------------------------------------------------------------

/// The extension object of a compressed buffer view.
#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct MeshoptView {
    buffer: usize,
    #[serde(default)]
    byte_offset: usize,
    byte_length: usize,
    byte_stride: usize,
    count: usize,
    mode: String,
    #[serde(default)]
    filter: Option<String>,
}

/// The decoded bytes of a meshopt-compressed view (`byteLength` long), `None` for a plain view.
/// Decoding is meshoptimizer's own (the `meshopt` crate builds it); its parameter contracts
/// (asserts in the C++ code) are checked here first, and malformed data is an error code.
fn decode_meshopt_view(view: &gltf::buffer::View, bytes: &Bytes) -> Fallible<Option<Vec<u8>>> {
    let Some(value) = view.extension_value("EXT_meshopt_compression") else {
        return Ok(None);
    };
    let ext =
        MeshoptView::deserialize(value).map_err(|e| format!("EXT_meshopt_compression: {e}"))?;
    let source = ext
        .byte_offset
        .checked_add(ext.byte_length)
        .and_then(|end| bytes.buffers.get(ext.buffer)?.get(ext.byte_offset..end))
        .ok_or("EXT_meshopt_compression: its data lies outside its buffer")?;
    let stride = ext.byte_stride;
    let decoded_length = ext
        .count
        .checked_mul(stride)
        .filter(|&n| n <= view.length())
        .ok_or_else(|| {
            format!(
                "EXT_meshopt_compression: {} elements of {stride} bytes do not fit the view's {} bytes",
                ext.count,
                view.length()
            )
        })?;
    bytes.budget.charge(view.length().div_ceil(4), || {
        format!("decoding buffer view {}", view.index())
    })?;
    let filter = ext.filter.as_deref().unwrap_or("NONE");
    let mut decoded = match ext.mode.as_str() {
        "ATTRIBUTES" => decode_attributes(source, ext.count, stride, filter)?,
        "TRIANGLES" | "INDICES" => {
            if filter != "NONE" {
                return Err(format!(
                    "EXT_meshopt_compression: filter {filter} on indices"
                ));
            }
            decode_indices(&ext.mode, source, ext.count, stride)?
        }
        other => return Err(format!("EXT_meshopt_compression: unknown mode '{other}'")),
    };
    debug_assert_eq!(decoded.len(), decoded_length);
    decoded.resize(view.length(), 0);
    Ok(Some(decoded))
}

/// meshoptimizer's five decoders, called through the `meshopt` crate's raw bindings (its 0.6
/// line wraps only two of them safely; 0.7 wraps all but needs a newer Rust than this
/// workspace's). Each writes exactly `count × size` bytes into `destination`; every parameter
/// contract the C++ code asserts is checked by the callers first (see [`decode_meshopt_view`]).
#[derive(Clone, Copy, PartialEq)]
enum Decoder {
    Vertices,
    Triangles,
    Indices,
}

fn run_decoder(decoder: Decoder, source: &[u8], count: usize, size: usize) -> Fallible<Vec<u8>> {
    let length = count
        .checked_mul(size)
        .ok_or("EXT_meshopt_compression: element count overflows")?;
    // u32 words: the filters read 2- and 4-byte values in place and need them aligned.
    let mut words = vec![0u32; length.div_ceil(4)];
    let destination = words.as_mut_ptr().cast::<std::ffi::c_void>();
    // SAFETY: `destination` holds at least count × size bytes, all the decoder writes; it
    // reads at most `source.len()` bytes of `source`.
    let code = unsafe {
        match decoder {
            Decoder::Vertices => meshopt::ffi::meshopt_decodeVertexBuffer(
                destination,
                count,
                size,
                source.as_ptr(),
                source.len(),
            ),
            Decoder::Triangles => meshopt::ffi::meshopt_decodeIndexBuffer(
                destination,
                count,
                size,
                source.as_ptr(),
                source.len(),
            ),
            Decoder::Indices => meshopt::ffi::meshopt_decodeIndexSequence(
                destination,
                count,
                size,
                source.as_ptr(),
                source.len(),
            ),
        }
    };
    if code != 0 {
        return Err(format!(
            "EXT_meshopt_compression: the compressed data is malformed (meshoptimizer error {code})"
        ));
    }
    let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    bytes.truncate(length);
    Ok(bytes)
}

fn decode_attributes(
    source: &[u8],
    count: usize,
    stride: usize,
    filter: &str,
) -> Fallible<Vec<u8>> {
    if stride == 0 || stride > 256 || stride % 4 != 0 {
        return Err(format!(
            "EXT_meshopt_compression: byteStride {stride} (ATTRIBUTES need 4 to 256, in fours)"
        ));
    }
    let filter_fn: Option<unsafe extern "C" fn(*mut std::ffi::c_void, usize, usize)> =
        match (filter, stride) {
            ("NONE", _) => None,
            ("OCTAHEDRAL", 4 | 8) => Some(meshopt::ffi::meshopt_decodeFilterOct),
            ("QUATERNION", 8) => Some(meshopt::ffi::meshopt_decodeFilterQuat),
            ("EXPONENTIAL", _) => Some(meshopt::ffi::meshopt_decodeFilterExp),
            (filter, stride) => {
                return Err(format!(
                    "EXT_meshopt_compression: filter '{filter}' with byteStride {stride}"
                ))
            }
        };
    let decoded = run_decoder(Decoder::Vertices, source, count, stride)?;
    let Some(filter_fn) = filter_fn else {
        return Ok(decoded);
    };
    let mut words: Vec<u32> = decoded
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    // SAFETY: `words` holds count × stride bytes, 4-aligned; the stride suits the filter
    // (checked above), which rewrites those bytes in place.
    unsafe { filter_fn(words.as_mut_ptr().cast(), count, stride) };
    Ok(words.iter().flat_map(|w| w.to_le_bytes()).collect())
}

fn decode_indices(mode: &str, source: &[u8], count: usize, stride: usize) -> Fallible<Vec<u8>> {
    let decoder = if mode == "TRIANGLES" {
        if count % 3 != 0 {
            return Err(format!(
                "EXT_meshopt_compression: TRIANGLES of {count} indices (not a multiple of 3)"
            ));
        }
        Decoder::Triangles
    } else {
        Decoder::Indices
    };
    if stride != 2 && stride != 4 {
        return Err(format!(
            "EXT_meshopt_compression: byteStride {stride} for indices (2 or 4)"
        ));
    }
    run_decoder(decoder, source, count, stride)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_refuses_past_its_limit() {
        let budget = Budget::new(10);
        let limit = BUDGET_FLOOR_VALUES + 10 * BUDGET_VALUES_PER_BYTE;
        assert!(budget.charge(limit as usize - 1, || "a".into()).is_ok());
        assert!(budget.charge(1, || "b".into()).is_ok());
        let m = budget
            .charge(1, || "reading accessor 3".into())
            .unwrap_err();
        assert!(m.starts_with("reading accessor 3 would take"), "{m}");
    }

    #[test]
    fn meshopt_round_trips_through_the_decoders() {
        let values: Vec<[f32; 3]> = (0..40).map(|i| [i as f32, 0.5, -(i as f32)]).collect();
        let encoded = meshopt::encoding::encode_vertex_buffer(&values).unwrap();
        let decoded = decode_attributes(&encoded, 40, 12, "NONE").unwrap();
        let expected: Vec<u8> = values
            .iter()
            .flatten()
            .flat_map(|f| f.to_le_bytes())
            .collect();
        assert_eq!(decoded, expected);
        let refused = [
            (10, "NONE", "stride not in fours"),
            (12, "OCTAHEDRAL", "octahedral needs 4 or 8"),
            (12, "COLOR", "not an EXT_meshopt_compression filter"),
        ];
        for (stride, filter, why) in refused {
            assert!(
                decode_attributes(&encoded, 40, stride, filter).is_err(),
                "{why}"
            );
        }
        assert!(
            decode_attributes(&encoded[..5], 40, 12, "NONE").is_err(),
            "truncated"
        );
        let indices: Vec<u32> = vec![0, 1, 2, 2, 1, 3];
        let encoded = meshopt::encoding::encode_index_buffer(&indices, 4).unwrap();
        let decoded = decode_indices("TRIANGLES", &encoded, 6, 2).unwrap();
        assert_eq!(decoded, [0, 0, 1, 0, 2, 0, 2, 0, 1, 0, 3, 0]);
        assert!(decode_indices("TRIANGLES", &encoded, 5, 2).is_err());
        assert!(decode_indices("TRIANGLES", &encoded, 6, 3).is_err());
    }
}
