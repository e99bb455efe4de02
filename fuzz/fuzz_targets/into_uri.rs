//! The URI resolver of glTF buffers and images (`faceret::io::uri::read_uri`, which the reader
//! and `run --into` share) on any URI, in a folder that holds a regular file, a sub-folder, a
//! FIFO and symlinks to a secret file outside it and to /dev/zero. Whatever the URI: no panic,
//! no block, and a file is only ever read when it is a regular file inside the folder — the
//! secret's marker never comes back.
//!
//! Input: the first byte picks what is wanted (a buffer of a few bytes, or an image), the rest
//! is the URI (bytes that are not UTF-8 replaced).
#![no_main]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use faceret::io::uri::{read_uri, Wanted};
use libfuzzer_sys::fuzz_target;

const MARKER: &[u8] = b"FUZZ-SECRET-MARKER";

/// The scratch folder (kept for the process) and the glTF's folder inside it.
fn folder() -> &'static (tempfile::TempDir, PathBuf) {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    DIR.get_or_init(|| {
        let t = tempfile::tempdir().expect("a scratch folder");
        let secret = t.path().join("secret.bin");
        std::fs::write(&secret, MARKER).unwrap();
        let f = t.path().join("avatar");
        std::fs::create_dir_all(f.join("sub")).unwrap();
        std::fs::write(f.join("a.bin"), [7u8; 64]).unwrap();
        std::fs::write(f.join("sub/skin.png"), b"\x89PNG\r\n\x1a\n").unwrap();
        let fifo = std::process::Command::new("mkfifo")
            .arg(f.join("pipe.bin"))
            .status();
        assert!(fifo.is_ok_and(|s| s.success()), "mkfifo");
        std::os::unix::fs::symlink(&secret, f.join("secret.bin")).unwrap();
        std::os::unix::fs::symlink(&secret, f.join("sub/up.png")).unwrap();
        std::os::unix::fs::symlink("/dev/zero", f.join("zero.bin")).unwrap();
        std::os::unix::fs::symlink("../avatar/a.bin", f.join("sub/a_again.bin")).unwrap();
        let f = f.canonicalize().unwrap();
        (t, f)
    })
}

fn inside(file: &Path, folder: &Path) -> bool {
    file.starts_with(folder) && std::fs::metadata(file).is_ok_and(|m| m.is_file())
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, uri)) = data.split_first() else {
        return;
    };
    let uri = String::from_utf8_lossy(uri);
    let wanted = match pick % 3 {
        0 => Wanted::Exactly(usize::from(pick / 3)),
        1 => Wanted::AtMost(u64::from(pick)),
        _ => Wanted::AtMost(1 << 20),
    };
    let (_, folder) = folder();
    let Ok(got) = read_uri(&uri, folder, wanted) else {
        return;
    };
    match (&got.file, wanted) {
        (Some(file), _) => {
            assert!(inside(file, folder), "{uri:?} read {}", file.display());
            assert!(
                !got.bytes.windows(MARKER.len()).any(|w| w == MARKER),
                "{uri:?} read the secret"
            );
        }
        (None, _) => assert!(uri.len() >= 5 && uri[..5].eq_ignore_ascii_case("data:")),
    }
    match wanted {
        Wanted::Exactly(n) if got.file.is_some() => assert_eq!(got.bytes.len(), n),
        Wanted::AtMost(n) => assert!(got.bytes.len() as u64 <= n),
        _ => {}
    }
});
