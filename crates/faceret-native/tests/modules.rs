//! The crate's modules import each other one way only (ARCHITECTURE.md, `faceret-native`):
//! each top-level module of `src/` has a rank, and may name only modules of a lower rank, so
//! no two modules can import each other, through any number of steps. The check reads every
//! `crate::` and `super::` path in the code (comments and string literals skipped); a module
//! of `src/` without a rank here fails it.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The ranks, bottom first. `operators` is the operator table alone, so that the errors that
/// list the operators and the decoder that reads the table do not import each other.
const RANKS: &[&[&str]] = &[
    &["operators"],
    &["error"],
    &["tensor", "gemm", "sparse"],
    &["onnx"],
    &["ops"],
    &["model"],
    &["plan"],
];

fn rank_of(module: &str) -> Option<usize> {
    RANKS.iter().position(|r| r.contains(&module))
}

/// The code of a file: comments and string literals blanked out.
fn code_only(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '/' if chars.peek() == Some(&'/') => {
                for c in chars.by_ref() {
                    if c == '\n' {
                        out.push('\n');
                        break;
                    }
                }
            }
            '"' => {
                while let Some(c) = chars.next() {
                    match c {
                        '\\' => {
                            chars.next();
                        }
                        '"' => break,
                        _ => {}
                    }
                }
                out.push_str("\"\"");
            }
            // a char literal such as '"'
            '\'' if chars.clone().nth(1) == Some('\'') => {
                chars.nth(1);
                out.push_str("' '");
            }
            _ => out.push(c),
        }
    }
    out
}

/// The top-level modules that `code`, in a file of top-level module `own` (`ops` for
/// `src/ops/shape.rs`), names through `crate::` and `super::` paths (`super::` of a file in a
/// folder is its own module).
fn named_modules(code: &str, own: &str, in_folder: bool) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    for (prefix, base) in [("crate::", None), ("super::", in_folder.then_some(own))] {
        for (at, _) in code.match_indices(prefix) {
            let before = code[..at].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                continue;
            }
            if let Some(module) = base {
                found.insert(module.to_string());
                continue;
            }
            let rest = &code[at + prefix.len()..];
            let group = rest
                .strip_prefix('{')
                .map(|g| &g[..g.find('}').unwrap_or(g.len())]);
            for entry in group.map_or(vec![rest], |g| g.split(',').collect()) {
                let name: String = entry
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() && name != "self" {
                    found.insert(name);
                }
            }
        }
    }
    found
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// Every import the ranks forbid, as `FILE: MODULE imports MODULE`, and the modules with no
/// rank.
fn violations(src: &Path) -> (Vec<String>, BTreeSet<String>) {
    let mut files = Vec::new();
    sources(src, &mut files);
    files.sort();
    let (mut bad, mut unranked) = (Vec::new(), BTreeSet::new());
    for file in files {
        let rel = file.strip_prefix(src).unwrap();
        let first = rel.iter().next().unwrap().to_string_lossy();
        let own = first.trim_end_matches(".rs").to_string();
        if own == "lib" {
            continue; // the root re-exports every module
        }
        let Some(rank) = rank_of(&own) else {
            unranked.insert(own);
            continue;
        };
        let in_folder = rel.components().count() > 1;
        let code = code_only(&std::fs::read_to_string(&file).unwrap());
        for named in named_modules(&code, &own, in_folder) {
            match rank_of(&named) {
                _ if named == own => {}
                Some(r) if r < rank => {}
                Some(_) => bad.push(format!("{}: {own} imports {named}", rel.display())),
                None => {
                    unranked.insert(named);
                }
            }
        }
    }
    (bad, unranked)
}

#[test]
fn every_module_imports_only_modules_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let (bad, unranked) = violations(&src);
    assert!(
        unranked.is_empty(),
        "modules with no rank in tests/modules.rs: {unranked:?}"
    );
    assert!(
        bad.is_empty(),
        "imports upward or sideways:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_scan_finds_imports_and_skips_comments() {
    let code = code_only(
        "use crate::{tensor::Tensor, error::NativeError};\n\
         //! [`crate::plan`]\n\
         const S: &str = \"crate::model\";\n\
         fn f() -> crate::ops::Op { super::x() }",
    );
    let found = named_modules(&code, "ops", true);
    let want: BTreeSet<String> = ["error", "ops", "tensor"].map(String::from).into();
    assert_eq!(found, want);
    let top = named_modules("use super::onnx::Node;", "model", false);
    assert_eq!(top, ["onnx".to_string()].into());
}
