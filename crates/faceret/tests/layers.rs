//! The layers of the `faceret` crate hold (ARCHITECTURE.md): every `crate::` and `super::`
//! path in the code of `src/` is resolved to the module it names, and a module may only name
//! modules of its own layer or of the layers it is allowed to import. The runtime's backends
//! (ort, native, tract) never import each other, and only the native one uses the executor
//! crate `faceret_native`. A new top-level module must be given a layer here before the test
//! passes.
//!
//! The check reads the source text: doc comments and comments are skipped (their links are
//! not imports), and so are string literals.

#[path = "support/source_graph.rs"]
mod source_graph;

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use source_graph::{
    circles, code_only, crate_sources, file_imports, module_of, paths_in, resolve, root_exports,
    shown,
};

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
    // The run workflow: the meshes of a run picked out of whole files (a part is found by its
    // shape, output's similarity, against the bundle's characters), and the run plan, whose
    // execution streams the take through the retargeter and whose guard keeps outputs off the
    // ONNX Runtime library the runtime loaded. Nothing below imports it.
    (
        "workflow",
        &["workflow"],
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

#[test]
fn no_module_imports_from_a_layer_above_its_own() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let files = crate_sources(&src);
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

/// No files import each other, through any number of steps: within a layer too (the layers
/// only forbid importing upward).
#[test]
fn no_files_import_each_other_in_a_circle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let files = crate_sources(&src);
    let lib = std::fs::read_to_string(src.join("lib.rs")).unwrap();
    let graph = file_imports(&files, &root_exports(&lib));
    let imports: usize = graph.values().map(BTreeSet::len).sum();
    assert!(imports > 100, "only {imports} imports between files found");
    let found: Vec<String> = circles(&graph).iter().map(|c| shown(c)).collect();
    assert!(found.is_empty(), "import circles:\n{}", found.join("\n"));
}

#[test]
fn the_circle_check_finds_circles_through_any_number_of_files() {
    let exports = HashMap::from([("Error".to_string(), "error".to_string())]);
    let file = |path: &str, text: &str| (PathBuf::from(path), text.to_string());
    let graph = file_imports(
        &[
            // two files, one through a root re-export
            file("error.rs", "use crate::backend::Backend;"),
            file("backend.rs", "fn f() -> crate::Error {}"),
            // three files, through super:: and a group (comments are no imports)
            file("io/gltf.rs", "use super::uri::resolve;"),
            file(
                "io/uri.rs",
                "use crate::{mesh::Mesh, error}; // crate::names",
            ),
            file(
                "mesh.rs",
                "use crate::io::gltf::x;\nmod tests { use super::Mesh; }",
            ),
            // a part using its parent's items and the parent its parts: no circle
            file(
                "io/mod.rs",
                "use crate::io::gltf::load;\nfn f() -> gltf::Scene {}",
            ),
            file("io/obj.rs", "use super::Scene;"),
            file("names.rs", "use crate::error::Error;"),
            file("lib.rs", "pub use error::Error;"),
        ],
        &exports,
    );
    let found: Vec<String> = circles(&graph).iter().map(|c| shown(c)).collect();
    assert_eq!(found, ["backend, error", "io::gltf, io::uri, mesh"]);
}
