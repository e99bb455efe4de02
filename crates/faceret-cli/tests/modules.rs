//! No files of the command import each other in a circle (read as the library's layer test
//! reads its own, with its module graph; `main.rs` is the root).

#[path = "../../faceret/tests/support/source_graph.rs"]
mod source_graph;

use std::collections::BTreeSet;
use std::path::Path;

#[test]
fn no_files_import_each_other_in_a_circle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    // main.rs is the crate's root, as lib.rs is a library's.
    let files: Vec<_> = source_graph::crate_sources(&src)
        .into_iter()
        .map(|(rel, text)| match rel.to_str() {
            Some("main.rs") => ("lib.rs".into(), text),
            _ => (rel, text),
        })
        .collect();
    let main = std::fs::read_to_string(src.join("main.rs")).unwrap();
    let graph = source_graph::file_imports(&files, &source_graph::root_exports(&main));
    let imports: usize = graph.values().map(BTreeSet::len).sum();
    assert!(imports > 10, "only {imports} imports between files found");
    let found: Vec<String> = source_graph::circles(&graph)
        .iter()
        .map(|c| source_graph::shown(c))
        .collect();
    assert!(found.is_empty(), "import circles:\n{}", found.join("\n"));
}
