//! The one resolver of the URIs a glTF file gives its buffers and images, used by the reader
//! ([`crate::io::gltf`], through `data`) and by `--into`'s writer
//! ([`crate::output::into`]), so what one reads the other copies.
//!
//! A glTF is a small JSON document that points at data, so a crafted one can point anywhere:
//! `/etc/passwd`, `../../secret`, `%2F`-encoded slashes, a symlink to `/etc/shadow`,
//! `/proc/self/environ`, `/dev/zero`, a FIFO. Only two kinds of URI are read:
//!
//! * a `data:` URI (base64 or percent-encoded text);
//! * a relative path, percent-decoded once (strictly: `%` and two hex digits), that stays
//!   inside the glTF's folder — no absolute path, no scheme, no `..` above the folder, no
//!   symlink that resolves outside it — and names a regular file ([`crate::files`]'s
//!   checks: no device, FIFO or folder, non-blocking open), of which at most the bytes wanted
//!   are read.
//!
//! Everything else is refused with a message that names the URI and tells nothing about what
//! lies outside the folder. `python/faceret_train/core/gltf.py` applies the same rules.

use std::io::Read;
use std::path::{Component, Path, PathBuf};

use base64::Engine;

/// How many bytes a URI must give.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wanted {
    /// A buffer: at least this many (its `byteLength`), of which exactly these are kept.
    Exactly(usize),
    /// An image: the whole file, at most this many bytes.
    AtMost(u64),
}

/// The bytes behind a URI, and the file they came from (`None` for a `data:` URI), which a
/// run that writes must not overwrite.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UriData {
    pub bytes: Vec<u8>,
    pub file: Option<PathBuf>,
}

/// Resolves `uri` of a glTF in `folder` as the module docs say; the error is a message
/// without the glTF's path (the caller adds it and which buffer or image this is).
pub fn read_uri(uri: &str, folder: &Path, wanted: Wanted) -> Result<UriData, String> {
    if starts_with_ignore_case(uri, "data:") {
        let bytes = decode_data_uri(uri)?;
        return match wanted {
            Wanted::AtMost(limit) if bytes.len() as u64 > limit => Err(format!(
                "its data: URI holds {} bytes, more than the {limit} read",
                bytes.len()
            )),
            _ => Ok(UriData { bytes, file: None }),
        };
    }
    if has_scheme(uri) {
        return Err(format!(
            "URI '{}' is not read: only data: URIs and relative paths inside the glTF's \
             folder are",
            shorten(uri)
        ));
    }
    let (bytes, file) = read_beside(uri, folder, wanted)?;
    Ok(UriData {
        bytes,
        file: Some(file),
    })
}

fn starts_with_ignore_case(text: &str, prefix: &str) -> bool {
    text.get(..prefix.len())
        .is_some_and(|p| p.eq_ignore_ascii_case(prefix))
}

/// `scheme:` before any `/` (RFC 3986), as in `file:`, `http:` or a Windows `C:`.
fn has_scheme(uri: &str) -> bool {
    match uri.split_once(':') {
        Some((scheme, _)) => {
            !scheme.is_empty()
                && !scheme.contains('/')
                && scheme
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
        }
        None => false,
    }
}

/// At most 80 characters of a URI, for messages.
pub(crate) fn shorten(uri: &str) -> String {
    match uri.char_indices().nth(80) {
        Some((i, _)) => format!("{}…", &uri[..i]),
        None => uri.to_string(),
    }
}

fn decode_data_uri(uri: &str) -> Result<Vec<u8>, String> {
    let (header, payload) = uri
        .split_once(',')
        .ok_or("data: URI without a comma before its data")?;
    if header.to_ascii_lowercase().ends_with(";base64") {
        let text: Vec<u8> = payload
            .bytes()
            .filter(|b| !b.is_ascii_whitespace())
            .collect();
        let engine = base64::engine::GeneralPurpose::new(
            &base64::alphabet::STANDARD,
            base64::engine::GeneralPurposeConfig::new()
                .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent)
                .with_decode_allow_trailing_bits(true),
        );
        engine
            .decode(text)
            .map_err(|e| format!("data: URI is not valid base64 ({e})"))
    } else {
        Ok(percent_decode(payload))
    }
}

/// The regular file `uri` (percent-encoded, relative) names inside `folder`, and its bytes.
/// Nothing outside the folder is looked at, so errors tell nothing about it.
fn read_beside(uri: &str, folder: &Path, wanted: Wanted) -> Result<(Vec<u8>, PathBuf), String> {
    let shown = shorten(uri);
    let decoded = String::from_utf8(percent_decode(uri))
        .map_err(|_| format!("URI '{shown}' is not valid UTF-8"))?;
    let relative = Path::new(&decoded);
    if decoded.contains('\0') || !stays_inside(relative) {
        return Err(format!(
            "URI '{shown}' leads outside the glTF's folder: only data: URIs and relative paths \
             inside it are read"
        ));
    }
    let folder = folder
        .canonicalize()
        .map_err(|e| format!("cannot resolve the glTF's folder ({e})"))?;
    let missing = |e: std::io::Error| format!("cannot read '{shown}' ({})", e.kind());
    let resolved = folder.join(relative).canonicalize().map_err(missing)?;
    if !resolved.starts_with(&folder) {
        return Err(format!(
            "'{shown}' is a link that leads outside the glTF's folder: not read"
        ));
    }
    let (file, size) = crate::files::open_regular(&resolved).map_err(|e| match e {
        crate::Error::Io { error, .. } => missing(error),
        _ => format!("'{shown}' is not a regular file: not read"),
    })?;
    let take = match wanted {
        Wanted::Exactly(length) if size < length as u64 => {
            return Err(format!(
                "'{shown}' has {size} bytes, its byteLength says {length}"
            ))
        }
        Wanted::Exactly(length) => length as u64,
        Wanted::AtMost(limit) if size > limit => {
            return Err(format!(
                "'{shown}' has {size} bytes, more than the {limit} read"
            ))
        }
        Wanted::AtMost(limit) => limit,
    };
    let mut data = Vec::new();
    data.try_reserve_exact(size.min(take) as usize)
        .map_err(|_| format!("'{shown}': {size} bytes do not fit in memory"))?;
    file.take(take).read_to_end(&mut data).map_err(missing)?;
    if let Wanted::Exactly(length) = wanted {
        if data.len() < length {
            return Err(format!(
                "'{shown}' gave {} bytes, its byteLength says {length}",
                data.len()
            ));
        }
    }
    Ok((data, resolved))
}

/// A relative path whose `..` never climb above its start.
fn stays_inside(path: &Path) -> bool {
    let mut depth = 0usize;
    for component in path.components() {
        match component {
            Component::Normal(_) => depth += 1,
            Component::CurDir => {}
            Component::ParentDir if depth > 0 => depth -= 1,
            Component::ParentDir | Component::RootDir | Component::Prefix(_) => return false,
        }
    }
    true
}

/// `%XX` (two hex digits) decoded; any other `%` kept as it is (`%+1` is not a byte).
pub fn percent_decode(text: &str) -> Vec<u8> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes
            .get(i + 1..i + 3)
            .filter(|h| h.iter().all(u8::is_ascii_hexdigit))
            .and_then(|h| std::str::from_utf8(h).ok())
            .and_then(|h| u8::from_str_radix(h, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(b)) => {
                out.push(b);
                i += 3;
            }
            (b, _) => {
                out.push(b);
                i += 1;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_must_stay_inside_the_folder() {
        assert!(stays_inside(Path::new("a.bin")));
        assert!(stays_inside(Path::new("sub/../a.bin")));
        assert!(stays_inside(Path::new("./sub/a.bin")));
        assert!(!stays_inside(Path::new("../a.bin")));
        assert!(!stays_inside(Path::new("sub/../../a.bin")));
        assert!(!stays_inside(Path::new("/etc/shadow")));
    }

    #[test]
    fn schemes_are_recognised() {
        assert!(has_scheme("file:///etc/passwd"));
        assert!(has_scheme("http://example.com/a.bin"));
        assert!(has_scheme("C:\\a.bin"));
        assert!(!has_scheme("a.bin"));
        assert!(!has_scheme("sub/a:b.bin"));
    }

    #[test]
    fn data_uris_decode_base64_with_or_without_padding_and_plain_text() {
        assert_eq!(
            decode_data_uri("data:application/octet-stream;base64,AQID").unwrap(),
            [1, 2, 3]
        );
        assert_eq!(decode_data_uri("data:;base64,AQ").unwrap(), [1]);
        assert_eq!(decode_data_uri("data:;base64,AQ==").unwrap(), [1]);
        assert_eq!(decode_data_uri("data:,a%20b").unwrap(), b"a b");
        assert!(decode_data_uri("data:;base64,A!").is_err());
        assert!(decode_data_uri("data:nothing").is_err());
    }

    #[test]
    fn percent_escapes_need_two_hex_digits() {
        assert_eq!(percent_decode("a%20b%zz%4"), b"a b%zz%4");
        assert_eq!(percent_decode("%+1"), b"%+1");
        assert_eq!(percent_decode("..%2F..%2Fetc"), b"../../etc");
    }
}
