//! Finding, at run time, what a faceret program uses from a checkout or an installation —
//! the ONNX Runtime library ([`crate::runtime::library`]), the CLI's demo bundle and benchmark
//! script — instead of a path baked in when it was built (wrong for a copied or installed
//! program, and for every other checkout).
//!
//! Only two kinds of place are trusted, because what is found here is loaded as code (the
//! library, a Python script) or used as a model without being asked for: explicit settings
//! (each user of [`Places`] puts its own environment variable first), and the program's own
//! folder and the folders above it (`target/release/faceret` of a checkout finds
//! `../../models/demo`; a copy of the program with what it needs beside it works too). The
//! current folder is never searched, nor its parents: a `.faceret/lib` planted in a shared
//! folder such as `/tmp` would otherwise run its code in everyone working below it. For the
//! same reason the walk up from the program stops before the first folder that others may
//! write to (world-writable, like `/tmp`), and that folder is not searched.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// Where a search starts: the program's folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Places {
    pub program_dir: Option<PathBuf>,
}

impl Places {
    /// This process's program (its real path: links resolved).
    pub fn here() -> Places {
        Places {
            program_dir: std::env::current_exe()
                .ok()
                .map(|e| std::fs::canonicalize(&e).unwrap_or(e))
                .and_then(|e| e.parent().map(Path::to_path_buf)),
        }
    }

    /// The program's folder and the folders above it, up to (not including) the first one
    /// others may write to.
    pub fn folders(&self) -> Vec<PathBuf> {
        let Some(dir) = &self.program_dir else {
            return Vec::new();
        };
        dir.ancestors()
            .take_while(|d| !others_may_write(d))
            .map(Path::to_path_buf)
            .collect()
    }

    /// `beside` (when given) in the program's folder, then `rel` in each of [`Places::folders`];
    /// each place once.
    pub fn candidates(&self, rel: &str, beside: Option<&str>) -> Vec<PathBuf> {
        let folders = self.folders();
        let mut out = Vec::new();
        let mut seen = HashSet::new();
        if let (Some(b), Some(first)) = (beside, folders.first()) {
            out.push(first.join(b));
            seen.insert(first.join(b));
        }
        for d in &folders {
            if seen.insert(d.join(rel)) {
                out.push(d.join(rel));
            }
        }
        out
    }

    /// The search in words, for errors: `looked for WHAT beside the program (DIR) and in the
    /// folders above it (never in the current folder)`.
    pub fn described(&self, what: &str) -> String {
        match &self.program_dir {
            Some(dir) => format!(
                "looked for {what} in the program's folder ({}) and the folders above it, up to \
                 the first one others may write to; the current folder is never searched",
                dir.display()
            ),
            None => format!(
                "looked for {what} nowhere: the program's own path is unknown, and the current \
                 folder is never searched"
            ),
        }
    }
}

/// Whether users other than the owner may create files in `dir` (world-writable, as `/tmp`).
/// A folder whose mode cannot be read counts as writable: it is not searched.
#[cfg(unix)]
pub fn others_may_write(dir: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(dir).map_or(true, |m| m.permissions().mode() & 0o002 != 0)
}

#[cfg(not(unix))]
pub fn others_may_write(_dir: &Path) -> bool {
    false
}

/// An environment variable's value, when set and not empty.
pub fn env_path(name: &str) -> Option<PathBuf> {
    std::env::var_os(name)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_programs_folder_and_those_above_it_are_searched() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        let release = root.join("checkout/target/release");
        std::fs::create_dir_all(&release).unwrap();
        let places = Places {
            program_dir: Some(release.clone()),
        };
        let rel = "models/demo";
        let got = places.candidates(rel, None);
        assert_eq!(got[0], release.join(rel));
        assert_eq!(got[2], root.join("checkout").join(rel));
        assert!(
            got.contains(&root.join(rel)),
            "the temporary folder itself is private"
        );
        let with_beside = places.candidates("tests/engine_bench.py", Some("engine_bench.py"));
        assert_eq!(with_beside[0], release.join("engine_bench.py"));
        assert!(places.described(rel).contains("never searched"));
    }

    #[cfg(unix)]
    #[test]
    fn the_walk_stops_below_a_folder_others_may_write_to() {
        use std::os::unix::fs::PermissionsExt;
        let t = tempfile::tempdir().unwrap();
        let shared = t.path().join("shared");
        let bin = shared.join("me/bin");
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o1777)).unwrap();
        let places = Places {
            program_dir: Some(bin.clone()),
        };
        assert_eq!(places.folders(), vec![bin.clone(), shared.join("me")]);
        assert!(!places
            .candidates(".faceret/lib", None)
            .contains(&shared.join(".faceret/lib")));
        // /tmp itself is never searched
        let tmp = Places {
            program_dir: Some(PathBuf::from("/tmp")),
        };
        assert!(tmp.folders().is_empty());
    }
}
