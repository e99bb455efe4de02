//! Finding, at run time, what a faceret program uses from a checkout or an installation —
//! the ONNX Runtime library ([`crate::runtime::library`]), the CLI's demo bundle and benchmark
//! script — instead of a path baked in when it was built (wrong for a copied or installed
//! program, and for every other checkout).
//!
//! The search is the same for all of them: the current folder and its parents (a checkout you
//! work in, and `cargo test`, which runs in the crate's folder of a checkout), then the
//! program's folder and its parents (`target/release/faceret` of a checkout finds
//! `../../models/demo`; a copy of the program with what it needs beside it works too). Each
//! user of [`Places`] puts its own environment variable first and says where it looked.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// Where a search starts: the current folder and the program's folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Places {
    pub cwd: Option<PathBuf>,
    pub program_dir: Option<PathBuf>,
}

impl Places {
    /// This process's current folder and program.
    pub fn here() -> Places {
        Places {
            cwd: std::env::current_dir().ok(),
            program_dir: std::env::current_exe()
                .ok()
                .and_then(|e| e.parent().map(Path::to_path_buf)),
        }
    }

    /// `rel` in the current folder and its parents, then in the program's folder (`beside`,
    /// when given, instead of `rel` there) and its parents; each place once. The current
    /// folder's own candidate stays relative, as a user would type it.
    pub fn candidates(&self, rel: &str, beside: Option<&str>) -> Vec<PathBuf> {
        let mut out = Vec::new();
        let mut seen = HashSet::new();
        let mut push = |shown: PathBuf, absolute: PathBuf| {
            if seen.insert(absolute) {
                out.push(shown);
            }
        };
        if let Some(cwd) = &self.cwd {
            push(PathBuf::from(rel), cwd.join(rel));
            for dir in cwd.ancestors().skip(1) {
                push(dir.join(rel), dir.join(rel));
            }
        }
        if let Some(dir) = &self.program_dir {
            if let Some(b) = beside {
                push(dir.join(b), dir.join(b));
            }
            for d in dir.ancestors() {
                push(d.join(rel), d.join(rel));
            }
        }
        out
    }

    /// [`Places::candidates`] with the current folder's made absolute too: for lists of
    /// places looked at, where a bare `.faceret/lib` would not say which.
    pub fn absolute_candidates(&self, rel: &str) -> Vec<PathBuf> {
        self.candidates(rel, None)
            .into_iter()
            .map(|p| match &self.cwd {
                Some(cwd) if p.is_relative() => cwd.join(p),
                _ => p,
            })
            .collect()
    }

    /// The search in words, for errors: `looked for WHAT in the current folder (...) and its
    /// parents and in the program's folder (...) and its parents`.
    pub fn described(&self, what: &str) -> String {
        let mut parts = Vec::new();
        if let Some(cwd) = &self.cwd {
            parts.push(format!(
                "the current folder ({}) and its parents",
                cwd.display()
            ));
        }
        if let Some(dir) = &self.program_dir {
            parts.push(format!(
                "the program's folder ({}) and its parents",
                dir.display()
            ));
        }
        format!("looked for {what} in {}", parts.join(" and in "))
    }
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
    fn the_cwd_and_its_parents_come_before_the_programs_folder() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        let places = Places {
            cwd: Some(root.join("work/deep")),
            program_dir: Some(root.join("checkout/target/release")),
        };
        let rel = "models/demo";
        let got = places.candidates(rel, None);
        assert_eq!(
            got[0],
            PathBuf::from(rel),
            "the current folder's stays relative"
        );
        assert_eq!(got[1], root.join("work").join(rel));
        let program = got
            .iter()
            .position(|p| *p == root.join("checkout/target/release").join(rel))
            .unwrap();
        let checkout = got
            .iter()
            .position(|p| *p == root.join("checkout").join(rel))
            .unwrap();
        assert!(program < checkout);
        // Shared parents are listed once.
        let n = got.iter().filter(|p| **p == root.join(rel)).count();
        assert_eq!(n, 1);
        let with_beside = places.candidates("tests/engine_bench.py", Some("engine_bench.py"));
        assert!(with_beside.contains(&root.join("checkout/target/release/engine_bench.py")));
        let absolute = places.absolute_candidates(rel);
        assert_eq!(absolute[0], root.join("work/deep").join(rel));
        assert!(absolute.iter().all(|p| p.is_absolute()));
    }
}
