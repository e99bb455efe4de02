//! Regression tests of the hardening findings (issue 11) on the Rust side: strict manifests
//! and landmark files (the cases shared with the Python tests in tests/fixtures/strict/), the
//! neighbour-count limit of the tables, huge OBJ indices, and the fuzz corpora: every seed is a
//! valid file of its reader and every saved reproducer (fuzz/regressions/) runs without a panic.

use std::path::{Path, PathBuf};

use faceret::bundle::Manifest;
use faceret::landmarks::LandmarkFile;
use faceret::tables::{NeighborTable, PoolingTables, MAX_NEIGHBOURS};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `(case, text)` of one list of tests/fixtures/strict/NAME.
fn strict_cases(name: &str, list: &str) -> Vec<(String, String)> {
    let path = repo().join("tests/fixtures/strict").join(name);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    doc[list]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["case"].as_str().unwrap().to_string(),
                c["text"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[test]
fn manifests_are_refused_and_taken_as_python_does() {
    let path = Path::new("faceret.json");
    let refused = strict_cases("manifests.json", "refused");
    assert!(refused.len() > 30);
    for (case, text) in refused {
        let err = Manifest::parse(&text, path)
            .err()
            .unwrap_or_else(|| panic!("{case}: taken"));
        let m = err.to_string();
        assert!(m.starts_with("faceret.json: "), "{case}: {m}");
    }
    for (case, text) in strict_cases("manifests.json", "accepted") {
        let m = Manifest::parse(&text, path).unwrap_or_else(|e| panic!("{case}: {e}"));
        assert!(!m.model.is_empty() && m.a.vertices > 0, "{case}");
    }
}

#[test]
fn manifest_errors_say_what_is_wrong() {
    let demo = std::fs::read_to_string(repo().join("models/demo/faceret.json")).unwrap();
    let path = Path::new("m.json");
    let cases = [
        (
            r#""model": "model.onnx""#,
            r#""model": "/etc/passwd""#,
            "inside the bundle folder",
        ),
        (
            r#""model": "model.onnx""#,
            r#""model": "../x""#,
            "inside the bundle folder",
        ),
        (r#""version": 1"#, r#""version": 1.0"#, "whole number"),
        (
            r#""landmark_count": 88"#,
            r#""landmark_count": 68"#,
            "landmark_count is 68",
        ),
        (
            r#""vertices": 3311"#,
            r#""vertices": "3311""#,
            "characters.a.vertices",
        ),
    ];
    for (from, to, words) in cases {
        assert!(demo.contains(from), "{from}");
        let m = Manifest::parse(&demo.replacen(from, to, 1), path)
            .unwrap_err()
            .to_string();
        assert!(m.contains(words), "{to}: {m}");
    }
    let m = Manifest::parse("[]", path).unwrap_err().to_string();
    assert!(m.contains("a list, not an object"), "{m}");
}

#[test]
fn landmark_files_are_refused_and_taken_as_python_does() {
    let path = Path::new("lm.json");
    for (case, text) in strict_cases("landmark_files.json", "refused") {
        let err = LandmarkFile::parse(&text, path)
            .err()
            .unwrap_or_else(|| panic!("{case}: taken"));
        assert!(err.to_string().starts_with("lm.json: "), "{case}: {err}");
    }
    for (case, text) in strict_cases("landmark_files.json", "accepted") {
        LandmarkFile::parse(&text, path).unwrap_or_else(|e| panic!("{case}: {e}"));
    }
}

/// A fan of `corners` points around vertex 0 (one polygon, fan-split): vertex 0 has
/// `corners - 1` neighbours.
fn fan(corners: u32) -> faceret::Mesh {
    let mut positions = vec![[0.0f32, 0.0, 0.0]];
    positions.extend((1..corners).map(|i| {
        let t = i as f32 / corners as f32 * std::f32::consts::TAU;
        [t.cos(), t.sin(), 0.0]
    }));
    let triangles = (1..corners - 1).map(|i| [0, i, i + 1]).collect();
    faceret::Mesh {
        positions,
        triangles,
        ..Default::default()
    }
}

#[test]
fn a_vertex_with_too_many_neighbours_is_refused_before_allocating() {
    let ok = fan(MAX_NEIGHBOURS as u32 + 1);
    let t = NeighborTable::from_edges(ok.vertex_count(), &ok.edges()).unwrap();
    assert_eq!(t.width, MAX_NEIGHBOURS + 1);
    let over = fan(MAX_NEIGHBOURS as u32 + 2);
    let m = NeighborTable::from_edges(over.vertex_count(), &over.edges())
        .unwrap_err()
        .to_string();
    assert!(m.contains("vertex 0 has 257 neighbours"), "{m}");
    // the issue's case: one polygon with all 26,719 corners (padded tables of over 4 GB)
    let huge = fan(26_719);
    let landmarks: Vec<u32> = (0..88).map(|i| i * 300).collect();
    let m = PoolingTables::compute(&huge.positions, &huge.edges(), &landmarks)
        .unwrap_err()
        .to_string();
    assert!(
        m.contains("vertex 0 has 26718 neighbours") && m.contains("split the huge polygon"),
        "{m}"
    );
    let m = NeighborTable::from_edges(3, &[(0, 5)])
        .unwrap_err()
        .to_string();
    assert!(m.contains("(0, 5)"), "{m}");
}

#[test]
fn huge_obj_indices_are_line_errors() {
    let path = Path::new("big.obj");
    let base = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    for index in [
        "99999999999999999999999",
        "9223372036854775808",
        "4294967297",
    ] {
        let text = format!("{base}f 1 2 {index}\n");
        let m = faceret::io::obj::parse_obj(&text, path)
            .unwrap_err()
            .to_string();
        assert!(m.starts_with("big.obj:4: "), "{index}: {m}");
    }
}

/// Every committed seed of the fuzz targets is a valid input of its reader (so the fuzzers
/// start from files that reach deep into the code).
#[test]
fn fuzz_seeds_are_valid_files() {
    let seeds = repo().join("fuzz/seeds");
    let read = |target: &str| -> Vec<(PathBuf, Vec<u8>)> {
        let mut files: Vec<_> = std::fs::read_dir(seeds.join(target))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{target}: no seeds");
        files
            .into_iter()
            .map(|p| {
                let bytes = std::fs::read(&p).unwrap();
                (p, bytes)
            })
            .collect()
    };
    for (p, b) in read("obj") {
        faceret::io::obj::parse_obj_bytes(&b, &p).unwrap();
    }
    for (p, b) in read("livelink_csv") {
        faceret::io::livelink::parse_livelink_bytes(&b, &p).unwrap();
    }
    for (p, b) in read("landmark_json") {
        LandmarkFile::parse(std::str::from_utf8(&b).unwrap(), &p).unwrap();
    }
    for (p, b) in read("bundle_manifest") {
        Manifest::parse(std::str::from_utf8(&b).unwrap(), &p).unwrap();
    }
    for (p, _) in read("gltf") {
        let scene = faceret::io::gltf::load_gltf(&p, 30.0).unwrap();
        assert!(scene.mesh.is_some(), "{}", p.display());
    }
    let dir = tempfile::tempdir().unwrap();
    for (p, b) in read("obj_sequence") {
        let frames = dir.path().join(p.file_stem().unwrap());
        std::fs::create_dir(&frames).unwrap();
        for chunk in String::from_utf8(b).unwrap().split("\n%%\n") {
            let (name, body) = chunk.split_once('\n').unwrap();
            std::fs::write(frames.join(format!("{name}.obj")), body).unwrap();
        }
        faceret::io::objseq::load_obj_sequence(&frames).unwrap();
    }
}

/// Inputs that once crashed or hung a fuzz target (fuzz/regressions/TARGET/), replayed through
/// the same reader: each must return (an error or a value), never panic.
#[test]
fn fuzz_regressions_replay_without_panics() {
    let root = repo().join("fuzz/regressions");
    let Ok(targets) = std::fs::read_dir(&root) else {
        return; // none saved
    };
    for target in targets {
        let target = target.unwrap().path();
        let name = target.file_name().unwrap().to_string_lossy().into_owned();
        for file in std::fs::read_dir(&target).unwrap() {
            let p = file.unwrap().path();
            let b = std::fs::read(&p).unwrap();
            match name.as_str() {
                "obj" => {
                    if let Ok(mesh) = faceret::io::obj::parse_obj_bytes(&b, &p) {
                        let _ = NeighborTable::from_edges(mesh.vertex_count(), &mesh.edges());
                    }
                }
                "livelink_csv" => {
                    let _ = faceret::io::livelink::parse_livelink_bytes(&b, &p);
                }
                "landmark_json" => {
                    if let Ok(text) = std::str::from_utf8(&b) {
                        let _ = LandmarkFile::parse(text, &p);
                    }
                }
                "bundle_manifest" => {
                    if let Ok(text) = std::str::from_utf8(&b) {
                        let _ = Manifest::parse(text, &p);
                    }
                }
                other => panic!("fuzz/regressions/{other}: no replay for this target"),
            }
        }
    }
}
