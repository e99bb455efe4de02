//! The layers of the `faceret` crate hold (ARCHITECTURE.md): every `crate::` and `super::`
//! path in the code of `src/` is resolved to the module it names, and a module may only name
//! modules of its own layer or of the layers it is allowed to import. The runtime's backends
//! (ort, native, tract) never import each other, and only the native one uses the executor
//! crate `faceret_native`. A new top-level module must be given a layer here before the test
//! passes.
//!
//! The check reads the source text: doc comments and comments are skipped (their links are
//! not imports), and so are string literals.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// The layers, bottom first: each layer's top-level modules and the layers it may import
/// (besides itself).
const LAYERS: &[(&str, &[&str], &[&str])] = &[
    ("foundation", &["error", "backend", "files", "locate"], &[]),
    ("model", &["mesh", "names", "animation"], &["foundation"]),
    ("io", &["io"], &["foundation", "model"]),
    (
        "landmarks",
        &["landmarks", "tables"],
        &["foundation", "model", "io"],
    ),
    (
        "bundle",
        &["bundle"],
        &["foundation", "model", "io", "landmarks"],
    ),
    ("runtime", &["runtime"], &["foundation", "bundle"]),
    (
        "retarget",
        &["retarget"],
        &["foundation", "model", "bundle", "runtime"],
    ),
    // The output forms take frames from a `FrameSource`: they never know a bundle or a
    // backend, so they write any producer's frames.
    ("output", &["output"], &["foundation", "model", "io"]),
    // A stream retargeted in real time: the retargeter and the rig fit together.
    (
        "live",
        &["live"],
        &[
            "foundation",
            "model",
            "io",
            "bundle",
            "runtime",
            "retarget",
            "output",
        ],
    ),
];

/// The inference backends inside `runtime`: none may import another.
const BACKENDS: &[&str] = &["ort_backend", "native", "tract_backend"];

/// The executor crate behind the native backend: only that backend names it.
const NATIVE_CRATE: &str = "faceret_native";

fn layer_of(module: &str) -> Option<&'static str> {
    LAYERS
        .iter()
        .find(|(_, mods, _)| mods.contains(&module))
        .map(|(name, ..)| *name)
}

fn may_import(from: &str, to: &str) -> bool {
    from == to
        || LAYERS
            .iter()
            .find(|(name, ..)| *name == from)
            .is_some_and(|(_, _, allowed)| allowed.contains(&to))
}

/// The module path of a source file under `src/` (`runtime/native/mod.rs` →
/// `["runtime", "native"]`; `lib.rs` → `[]`).
fn module_of(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let file = parts.pop().unwrap_or_default();
    let stem = file.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    parts
}

/// The code of a file: comments and string literals blanked out.
fn code_only(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let b = text.as_bytes();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
            i += 2;
            while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                i += 1;
            }
            i += 2;
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'\'' && b.get(i + 2) == Some(&b'\'') {
            // a char literal such as '"'
            i += 3;
            out.push_str("' '");
        } else {
            out.push(b[i] as char);
            i += 1;
        }
    }
    out
}

fn ident_at(s: &[u8], mut i: usize) -> (String, usize) {
    let start = i;
    while i < s.len() && (s[i].is_ascii_alphanumeric() || s[i] == b'_') {
        i += 1;
    }
    (String::from_utf8_lossy(&s[start..i]).into_owned(), i)
}

/// The inline modules (`mod tests { ... }`) open at each byte of `code`, as the ranges
/// they span and their names.
fn inline_modules(code: &str) -> Vec<(usize, usize, String)> {
    let s = code.as_bytes();
    let mut open: Vec<(usize, Option<(usize, String)>)> = Vec::new(); // (depth, module)
    let mut spans = Vec::new();
    let mut pending: Option<String> = None;
    let mut i = 0;
    while i < s.len() {
        let boundary = i == 0 || !(s[i - 1].is_ascii_alphanumeric() || s[i - 1] == b'_');
        let (word, end) = ident_at(s, i);
        if boundary && word == "mod" {
            let rest = code[end..].trim_start();
            let (name, after) = ident_at(rest.as_bytes(), 0);
            if !name.is_empty() && rest[after..].trim_start().starts_with('{') {
                pending = Some(name);
            }
            i = end;
            continue;
        }
        if !word.is_empty() {
            i = end;
            continue;
        }
        match s[i] {
            b'{' => open.push((open.len(), pending.take().map(|n| (i, n)))),
            b'}' => {
                if let Some((_, Some((start, name)))) = open.pop() {
                    spans.push((start, i, name));
                }
            }
            b';' => pending = None,
            _ => {}
        }
        i += 1;
    }
    spans
}

/// Every path that starts with `crate::` or `super::` in `code`, with `{a, b::c}` groups
/// expanded (each entry's first two segments are enough to place it), each with the inline
/// modules it is written in.
fn paths_in(code: &str) -> Vec<(Vec<String>, Vec<String>)> {
    let modules = inline_modules(code);
    let inside = |at: usize| -> Vec<String> {
        let mut m: Vec<&(usize, usize, String)> = modules
            .iter()
            .filter(|(a, b, _)| *a < at && at < *b)
            .collect();
        m.sort_by_key(|(a, ..)| *a);
        m.into_iter().map(|(.., n)| n.clone()).collect()
    };
    let s = code.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        let boundary = i == 0 || !(s[i - 1].is_ascii_alphanumeric() || s[i - 1] == b'_');
        let (word, end) = ident_at(s, i);
        if word.is_empty() {
            i += 1;
            continue;
        }
        if boundary && (word == "crate" || word == "super") && s[end..].starts_with(b"::") {
            let mut segments = vec![word];
            let mut j = end;
            loop {
                if !s[j..].starts_with(b"::") {
                    break;
                }
                j += 2;
                if s.get(j) == Some(&b'{') {
                    // a group: one path per top-level entry
                    let mut depth = 0;
                    let mut entry_start = j + 1;
                    let mut k = j;
                    while k < s.len() {
                        match s[k] {
                            b'{' => depth += 1,
                            b'}' | b',' if depth == 1 => {
                                let entry = code[entry_start..k].trim();
                                let mut p = segments.clone();
                                p.extend(
                                    entry
                                        .split("::")
                                        .take(2)
                                        .map(|x| x.trim().trim_matches('{').trim().to_string())
                                        .filter(|x| !x.is_empty()),
                                );
                                out.push((p, inside(i)));
                                entry_start = k + 1;
                                if s[k] == b'}' {
                                    break;
                                }
                            }
                            b'}' => depth -= 1,
                            _ => {}
                        }
                        k += 1;
                    }
                    segments.clear();
                    j = k + 1;
                    break;
                }
                let (next, e) = ident_at(s, j);
                if next.is_empty() {
                    break;
                }
                segments.push(next);
                j = e;
            }
            if !segments.is_empty() {
                out.push((segments, inside(i)));
            }
            i = j.max(i + 1);
        } else {
            i = end;
        }
    }
    out
}

/// `path` as seen from `module`, resolved to a path from the crate root.
fn resolve(module: &[String], path: &[String]) -> Vec<String> {
    let mut base: Vec<String> = Vec::new();
    let mut rest = path;
    if rest.first().map(String::as_str) == Some("crate") {
        rest = &rest[1..];
    } else {
        base = module.to_vec();
        while rest.first().map(String::as_str) == Some("super") {
            base.pop();
            rest = &rest[1..];
        }
    }
    base.extend(rest.iter().cloned());
    base
}

/// Items `lib.rs` re-exports at the crate root (`crate::Error`), by the module they are from.
fn root_exports(lib: &str) -> HashMap<String, String> {
    let mut map = HashMap::new();
    for (path, _) in paths_in(&code_only(lib).replace("pub use ", "pub use crate::")) {
        if let [_, module, item] = &path[..] {
            map.insert(item.clone(), module.clone());
        }
    }
    map
}

/// Whether `code` names the crate `name` (a path through it: `name::`).
fn names_crate(code: &str, name: &str) -> bool {
    code.match_indices(name).any(|(at, _)| {
        let before = code[..at].chars().next_back();
        let boundary = !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_');
        boundary && code[at + name.len()..].starts_with("::")
    })
}

/// Every import across layers or between backends that the rules forbid, as
/// `FILE: MODULE imports PATH (LAYER → LAYER)`.
fn violations(
    files: &[(PathBuf, String)],
    exports: &HashMap<String, String>,
) -> (Vec<String>, BTreeSet<String>, usize) {
    let mut checked = 0;
    let mut bad = Vec::new();
    let mut unplaced = BTreeSet::new();
    for (rel, text) in files {
        let module = module_of(rel);
        let Some(top) = module.first() else { continue };
        let Some(from) = layer_of(top) else {
            unplaced.insert(top.clone());
            continue;
        };
        let code = code_only(text);
        if names_crate(&code, NATIVE_CRATE) && backend_of(&module) != Some("native") {
            bad.push(format!(
                "{}: {} uses {NATIVE_CRATE} (only the native backend does)",
                rel.display(),
                module.join("::")
            ));
        }
        for (path, inline) in paths_in(&code) {
            let mut within = module.clone();
            within.extend(inline);
            let mut target = resolve(&within, &path);
            if let Some(m) = target.first().and_then(|item| exports.get(item)) {
                target.insert(0, m.clone());
            }
            let Some(first) = target.first() else {
                continue;
            };
            let Some(to) = layer_of(first) else {
                unplaced.insert(first.clone());
                continue;
            };
            checked += 1;
            let shown = format!(
                "{}: {} imports {}",
                rel.display(),
                module.join("::"),
                target.join("::")
            );
            if !may_import(from, to) {
                bad.push(format!("{shown} ({from} → {to})"));
            }
            if let (Some(a), Some(b)) = (backend_of(&module), backend_of(&target)) {
                if a != b {
                    bad.push(format!("{shown} (backend {a} → backend {b})"));
                }
            }
        }
    }
    (bad, unplaced, checked)
}

/// The backend a module path is in (`runtime::native::check` → `native`).
fn backend_of(m: &[String]) -> Option<&str> {
    match m {
        [runtime, backend, ..] if runtime == "runtime" && BACKENDS.contains(&backend.as_str()) => {
            Some(backend)
        }
        _ => None,
    }
}

fn sources(dir: &Path, root: &Path, out: &mut Vec<(PathBuf, String)>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            sources(&p, root, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            let text = std::fs::read_to_string(&p).unwrap();
            out.push((p.strip_prefix(root).unwrap().to_path_buf(), text));
        }
    }
}

#[test]
fn no_module_imports_from_a_layer_above_its_own() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &src, &mut files);
    let lib = std::fs::read_to_string(src.join("lib.rs")).unwrap();
    let (bad, unplaced, checked) = violations(&files, &root_exports(&lib));
    // The parser finds the crate's imports (a few hundred), not nothing.
    assert!(checked > 200, "only {checked} imports found");
    assert!(
        unplaced.is_empty(),
        "modules with no layer in tests/layers.rs: {unplaced:?}"
    );
    assert!(
        bad.is_empty(),
        "imports the layers forbid:\n{}",
        bad.join("\n")
    );
    // Every layer's modules exist (the table is not stale).
    let top: BTreeSet<String> = files
        .iter()
        .filter_map(|(rel, _)| module_of(rel).first().cloned())
        .collect();
    for (layer, mods, _) in LAYERS {
        for m in *mods {
            assert!(top.contains(*m), "layer {layer}: no module {m}");
        }
    }
}

#[test]
fn the_check_finds_upward_imports_and_backends_importing_each_other() {
    let exports = HashMap::from([("Retargeter".to_string(), "retarget".to_string())]);
    let file = |path: &str, text: &str| (PathBuf::from(path), text.to_string());
    let (bad, unplaced, _) = violations(
        &[
            // upward: the model layer naming the runtime, through a group and a re-export
            file(
                "mesh.rs",
                "use crate::{error::Error, runtime::Backend};\nfn f() -> crate::Retargeter {}",
            ),
            // output may not know the bundle, even through super::super
            file("output/rig.rs", "use super::super::bundle::Side;"),
            // a backend using another, and the executor crate outside its backend
            file(
                "runtime/native/check.rs",
                "use crate::runtime::ort_backend::x;",
            ),
            file("runtime/mod.rs", "use faceret_native::Plan;"),
            // allowed: the same layer, lower layers, the runtime's shared items
            file(
                "runtime/native/mod.rs",
                "use super::{Backend, Engine};\nuse crate::bundle::Side;\nuse faceret_native::Plan;",
            ),
            file(
                "io/gltf.rs",
                "use super::gltf_data;\n// [`crate::output::into`]\n\
                 mod tests { use super::super::gltf_data; }",
            ),
            file("tables.rs", "const S: &str = \"crate::retarget::x\";"),
            // a module the table does not know
            file("shiny.rs", "use crate::mesh::Mesh;"),
        ],
        &exports,
    );
    let joined = bad.join("\n");
    assert!(
        joined.contains("mesh imports runtime::Backend (model → runtime)"),
        "{joined}"
    );
    assert!(
        joined.contains("mesh imports retarget::Retargeter (model → retarget)"),
        "{joined}"
    );
    assert!(
        joined.contains("output::rig imports bundle::Side (output → bundle)"),
        "{joined}"
    );
    assert!(
        joined.contains("(backend native → backend ort_backend)"),
        "{joined}"
    );
    assert!(
        joined.contains("runtime uses faceret_native (only the native backend does)"),
        "{joined}"
    );
    assert_eq!(bad.len(), 5, "{joined}");
    assert_eq!(unplaced, BTreeSet::from(["shiny".to_string()]));
}
