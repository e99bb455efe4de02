//! The viewer's split holds (ARCHITECTURE.md): the logic lives in plain modules that are
//! tested without a window — they never name egui, eframe or OpenGL, nor the UI in `app/` —
//! and only `app/` (the egui UI), `render` (the OpenGL drawing) and `lib` (starting the
//! window) touch the GUI crates. And no files import each other in a circle (read as the
//! library's layer test reads its own, with its module graph).

#[path = "../../faceret/tests/support/source_graph.rs"]
mod source_graph;

use std::collections::BTreeSet;
use std::path::Path;

/// Modules allowed to use egui / eframe / glow.
const GUI: &[&str] = &["lib.rs", "main.rs", "render.rs"];

/// The code of a line, without its comment.
fn code(line: &str) -> &str {
    line.split("//").next().unwrap_or("")
}

/// Whether `word` occurs in `text` as a path segment (`eframe::`, not `wireframe`).
fn names(text: &str, word: &str) -> bool {
    text.match_indices(word).any(|(i, _)| {
        let before = text[..i].chars().next_back();
        let after = text[i + word.len()..].chars().next();
        !before.is_some_and(|c| c.is_alphanumeric() || c == '_')
            && !after.is_some_and(|c| c.is_alphanumeric() || c == '_')
    })
}

#[test]
fn names_are_found_as_words() {
    assert!(names("use eframe::egui;", "eframe") && names("x: egui::Ui", "egui"));
    assert!(!names("pub wireframe: bool", "eframe") && !names("my_egui_thing", "egui"));
    assert!(names("crate::app::ViewerApp", "crate::app"));
}

#[test]
fn plain_modules_use_neither_the_gui_nor_the_app() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut bad = Vec::new();
    let mut plain = 0;
    for entry in std::fs::read_dir(&src).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() || !name.ends_with(".rs") || GUI.contains(&name.as_str()) {
            continue;
        }
        plain += 1;
        let text = std::fs::read_to_string(&path).unwrap();
        for (n, line) in text.lines().enumerate() {
            let c = code(line);
            for word in ["egui", "eframe", "glow", "crate::app"] {
                if names(c, word) {
                    bad.push(format!("src/{name}:{}: {}", n + 1, line.trim()));
                }
            }
        }
    }
    assert!(plain >= 10, "only {plain} plain modules found");
    assert!(
        bad.is_empty(),
        "GUI use outside app/ and render:\n{}",
        bad.join("\n")
    );
}

#[test]
fn no_files_import_each_other_in_a_circle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let files = source_graph::crate_sources(&src);
    let lib = std::fs::read_to_string(src.join("lib.rs")).unwrap();
    let graph = source_graph::file_imports(&files, &source_graph::root_exports(&lib));
    let imports: usize = graph.values().map(BTreeSet::len).sum();
    assert!(imports > 30, "only {imports} imports between files found");
    let found: Vec<String> = source_graph::circles(&graph)
        .iter()
        .map(|c| source_graph::shown(c))
        .collect();
    assert!(found.is_empty(), "import circles:\n{}", found.join("\n"));
}
