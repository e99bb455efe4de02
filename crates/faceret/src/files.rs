//! Reading an input file safely: only a regular file, and at most a bounded number of bytes.
//!
//! Every reader of the library (the io formats, landmark files, the bundle, the native backend's
//! model) goes through [`read_regular`] (or [`open_regular`] for the
//! ones that check the size themselves), because a path can name anything: a symlink to
//! `/dev/zero` never ends and fills memory, a FIFO blocks the reader forever, a folder is not
//! an input. The file type is checked on the path before opening (opening a FIFO for reading
//! waits for a writer), the file is opened non-blocking so that a FIFO swapped in between
//! cannot block either, and the type is checked again on the open handle; the read itself is
//! capped (`Read::take`) so a file that grows while it is read, or a kernel file whose size
//! says 0 (`/proc`), still ends. `python/faceret_train/core/files.py` does the same.

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};

/// The most bytes read from a JSON file (a bundle manifest, a landmark file): real ones are
/// kilobytes.
pub const MAX_JSON_BYTES: u64 = 64 << 20;
/// The most bytes read from any other input (a mesh, an animation, a CSV take, an image an
/// avatar embeds). A GLB cannot exceed 4 GiB; a face rig is megabytes.
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// The whole of the regular file `path`, which must hold at most `limit` bytes; otherwise an
/// error naming the file and the problem.
pub fn read_regular(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let (file, size) = open_regular(path)?;
    if size > limit {
        return Err(too_big(path, size, limit));
    }
    let mut data = Vec::new();
    data.try_reserve_exact(size as usize)
        .map_err(|_| Error::format(path, format!("{size} bytes do not fit in memory")))?;
    file.take(limit.saturating_add(1))
        .read_to_end(&mut data)
        .map_err(|e| Error::io(path, e))?;
    if data.len() as u64 > limit {
        return Err(too_big(path, data.len() as u64, limit));
    }
    Ok(data)
}

/// [`read_regular`] as text; bytes that are not UTF-8 are an error naming the file.
pub fn read_regular_text(path: &Path, limit: u64) -> Result<String> {
    String::from_utf8(read_regular(path, limit)?).map_err(|e| {
        Error::format(
            path,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// The regular file `path`, opened for reading, and its size.
pub fn open_regular(path: &Path) -> Result<(std::fs::File, u64)> {
    check_regular(
        path,
        &std::fs::metadata(path).map_err(|e| Error::io(path, e))?,
    )?;
    let file = open_nonblocking(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    check_regular(path, &meta)?;
    Ok((file, meta.len()))
}

/// Whether `path` names a regular file (a symlink is followed): what a reader may open.
pub fn is_regular(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| m.is_file())
}

/// Why an existing `path` is not an input: the error for a folder, device, FIFO or socket.
pub fn not_regular(path: &Path, meta: &std::fs::Metadata) -> Error {
    let what = if meta.is_dir() {
        "a folder"
    } else {
        "a device, FIFO or socket"
    };
    Error::format(path, format!("not a regular file ({what}): not read"))
}

fn check_regular(path: &Path, meta: &std::fs::Metadata) -> Result<()> {
    if meta.is_file() {
        Ok(())
    } else {
        Err(not_regular(path, meta))
    }
}

fn too_big(path: &Path, size: u64, limit: u64) -> Error {
    Error::format(
        path,
        format!(
            "{size} bytes, more than the {} MiB faceret reads from such a file",
            limit >> 20
        ),
    )
}

#[cfg(unix)]
fn open_nonblocking(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    // Non-blocking only matters for a FIFO (open returns at once); regular files ignore it.
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
}

#[cfg(not(unix))]
fn open_nonblocking(path: &Path) -> std::io::Result<std::fs::File> {
    std::fs::File::open(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_files_are_read_within_their_limit() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a.txt");
        std::fs::write(&file, b"hello").unwrap();
        assert_eq!(read_regular(&file, 5).unwrap(), b"hello");
        let e = read_regular(&file, 4).unwrap_err().to_string();
        assert!(
            e.contains("a.txt") && e.contains("5 bytes, more than"),
            "{e}"
        );
        let e = read_regular(dir.path(), 100).unwrap_err().to_string();
        assert!(e.contains("not a regular file (a folder)"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn devices_and_fifos_are_refused_without_blocking() {
        let e = read_regular(Path::new("/dev/zero"), 100)
            .unwrap_err()
            .to_string();
        assert!(e.contains("/dev/zero: not a regular file (a device"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read_regular(&fifo, 100).unwrap_err().to_string();
        assert!(e.contains("not a regular file (a device, FIFO"), "{e}");
        let link = dir.path().join("zero.obj");
        std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
        assert!(read_regular(&link, 100).is_err());
    }
}
