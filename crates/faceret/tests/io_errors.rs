//! Bad input files through the public entry points: every error names the file, and OBJ/CSV
//! errors the line, so a user can find the problem.

use std::path::{Path, PathBuf};

use faceret::io::{load_mesh, load_scene, DEFAULT_FPS};

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn error_of(path: &Path) -> String {
    load_scene(path, DEFAULT_FPS)
        .expect_err("must be an error")
        .to_string()
}

const TRIANGLE: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";

#[test]
fn obj_errors_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "truncated.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1",
            ":3:",
            "3 coordinates",
        ),
        (
            "number.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0.1e+\nf 1 2 3\n",
            ":3:",
            "not a number",
        ),
        (
            "range.obj",
            &format!("{TRIANGLE}f 1 2 4\n"),
            ":5:",
            "vertex 4",
        ),
        (
            "zero.obj",
            &format!("{TRIANGLE}f 0 1 2\n"),
            ":5:",
            "start at 1",
        ),
        (
            "nan.obj",
            "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n",
            ":2:",
            "not finite",
        ),
        ("face.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n", ":3:", "at least 3"),
    ];
    for (name, text, line, problem) in cases {
        let m = error_of(&write(dir.path(), name, text));
        assert!(m.contains(&format!("{name}{line}")), "{name}: {m}");
        assert!(m.contains(problem), "{name}: {m}");
    }
}

#[test]
fn empty_obj_meshes_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in [
        ("empty.obj", ""),
        ("points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
    ] {
        let m = error_of(&write(dir.path(), name, text));
        assert!(m.contains(name), "{m}");
    }
}

#[test]
fn gltf_without_triangles_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"{"asset": {"version": "2.0"}, "meshes": [], "nodes": [{}]}"#;
    let m = error_of(&write(dir.path(), "empty.gltf", text));
    assert!(
        m.contains("empty.gltf") && m.contains("no triangle mesh primitive"),
        "{m}"
    );
}

#[test]
fn csv_errors_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = "Timecode,BlendShapeCount,JawOpen\n00:00:00:00.0,1,0.5\n00:00:00:01.0,1,abc\n";
    let m = error_of(&write(dir.path(), "take.csv", text));
    assert!(m.contains("take.csv:3:") && m.contains("JawOpen"), "{m}");
}

#[test]
fn dispatch_by_extension_and_folder() {
    let dir = tempfile::tempdir().unwrap();
    let obj = write(dir.path(), "tri.OBJ", TRIANGLE);
    assert_eq!(load_mesh(&obj).unwrap().triangle_count(), 1);
    let csv = write(
        dir.path(),
        "take.csv",
        "Timecode,BlendShapeCount,JawOpen\n00:00:00:00.0,1,1\n",
    );
    assert!(load_mesh(&csv)
        .unwrap_err()
        .to_string()
        .contains("take.csv"));
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    write(&frames, "1.obj", TRIANGLE);
    write(&frames, "2.obj", TRIANGLE);
    let scene = load_scene(&frames, DEFAULT_FPS).unwrap();
    assert_eq!(scene.animations[0].frame_count(), 2);
    let m = error_of(&write(dir.path(), "mesh.fbx", ""));
    assert!(m.contains("mesh.fbx"), "{m}");
}
