//! glTF files the reader refuses, each with an error naming the file and the problem, never a
//! panic: malformed geometry, morph targets and animations, unreadable containers; buffer URIs
//! that leave the glTF's folder or name no regular file; accessors reused until the decoded
//! values would outgrow the file's budget. The files are built by hand
//! (`support/gltf_files.rs`).

#[path = "support/gltf_files.rs"]
mod gltf_files;

use std::path::{Path, PathBuf};

use faceret::io::gltf::load_gltf;
use faceret::io::Scene;
use gltf_files::{glb, rich_scene, write, write_glb, Builder, QUAD};
use serde_json::{json, Value};

/// A minimal one-triangle file, changed by `edit` before it is written as `name`.
fn broken(dir: &Path, name: &str, edit: impl FnOnce(&mut Builder, &mut Value)) -> String {
    let mut b = Builder::default();
    let positions = b.vec3(&QUAD[..3]);
    let indices = b.u16s(&[0, 1, 2]);
    let mut doc = json!({
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": positions}, "indices": indices}]}]
    });
    edit(&mut b, &mut doc);
    let path = write(dir, name, &glb(&b.document(doc, None), &b.bin));
    let result = load_gltf(&path, 30.0);
    let message = result.expect_err("must be an error").to_string();
    assert!(
        message.contains(name),
        "message does not name the file: {message}"
    );
    message
}

#[test]
fn files_without_triangles_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let m = broken(dir.path(), "points.glb", |_, doc| {
        doc["meshes"][0]["primitives"][0]["mode"] = json!(0);
    });
    assert!(
        m.contains("no triangle mesh primitive with POSITION"),
        "{m}"
    );
    let m = broken(dir.path(), "nomesh.glb", |_, doc| {
        doc["nodes"][0] = json!({});
    });
    assert!(
        m.contains("no triangle mesh primitive with POSITION"),
        "{m}"
    );
}

#[test]
fn bad_indices_and_layouts_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let m = broken(dir.path(), "index.glb", |b, doc| {
        let i = b.u16s(&[0, 1, 7]);
        doc["meshes"][0]["primitives"][0]["indices"] = json!(i);
    });
    assert!(m.contains("index 7"), "{m}");
    let m = broken(dir.path(), "vec2.glb", |b, doc| {
        let p = b.floats(&[0.0; 6], "VEC2");
        b.accessors[p]["min"] = json!([0.0, 0.0, 0.0]);
        b.accessors[p]["max"] = json!([0.0, 0.0, 0.0]);
        doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(p);
    });
    assert!(m.contains("Vec2"), "{m}");
    let m = broken(dir.path(), "float_indices.glb", |b, doc| {
        let i = b.floats(&[0.0, 1.0, 2.0], "SCALAR");
        doc["meshes"][0]["primitives"][0]["indices"] = json!(i);
    });
    assert!(m.contains("unsigned integer"), "{m}");
    broken(dir.path(), "position_index.glb", |_, doc| {
        doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(99);
    });
    broken(dir.path(), "zero_count.glb", |b, _| {
        b.accessors[1]["count"] = json!(0);
    });
    broken(dir.path(), "overrun.glb", |b, _| {
        b.accessors[0]["count"] = json!(1_000_000_000_000u64);
    });
    broken(dir.path(), "stride.glb", |b, _| {
        b.views[0]["byteStride"] = json!(4);
    });
    broken(dir.path(), "view.glb", |b, _| {
        b.views[0]["byteOffset"] = json!(u64::MAX / 2);
    });
}

#[test]
fn bad_morph_targets_and_animations_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let m = broken(dir.path(), "target.glb", |b, doc| {
        let t = b.vec3(&QUAD);
        doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
    });
    assert!(m.contains("4 offsets for 3 vertices"), "{m}");
    let m = broken(dir.path(), "sparse.glb", |b, doc| {
        let t = b.sparse_vec3(3, &[5], &[[1.0; 3]]);
        doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
    });
    assert!(m.contains("sparse index 5"), "{m}");
    let m = broken(dir.path(), "outputs.glb", |b, doc| {
        let t = b.vec3(&QUAD[..3]);
        doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
        let input = b.floats(&[0.0, 1.0], "SCALAR");
        let output = b.floats(&[0.0, 1.0, 2.0], "SCALAR");
        doc["animations"] = json!([{"samplers": [{"input": input, "output": output}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    });
    assert!(m.contains("3 outputs for 2 keys"), "{m}");
    let m = broken(dir.path(), "times.glb", |b, doc| {
        let t = b.vec3(&QUAD[..3]);
        doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
        let input = b.floats(&[1.0, 0.0], "SCALAR");
        let output = b.floats(&[0.0, 1.0], "SCALAR");
        doc["animations"] = json!([{"samplers": [{"input": input, "output": output}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    });
    assert!(m.contains("increasing"), "{m}");
}

/// A file with a problem in each of hundreds of accessors gets one short line: the first few
/// problems and a count, not every one.
#[test]
fn many_problems_make_one_short_line() {
    let dir = tempfile::tempdir().unwrap();
    let m = broken(dir.path(), "many.glb", |b, _| {
        for _ in 0..200 {
            b.accessor(json!({"componentType": 1, "count": 3, "type": "VEC3"}));
        }
    });
    assert!(
        m.contains("invalid glTF: accessors[2].componentType"),
        "{m}"
    );
    assert!(m.contains("and 197 more problems"), "{m}");
    assert!(m.len() < 400, "{} characters: {m}", m.len());
    assert!(!m.contains('\n'), "{m}");
}

#[test]
fn unreadable_containers_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in [
        ("garbage.gltf", b"not json at all".to_vec()),
        ("short.glb", b"glTF\x02\0\0\0\x04\0\0\0".to_vec()),
        ("truncated.glb", b"glTF\x02\0\0\0\xff\0\0\0JSON".to_vec()),
        (
            "uri.gltf",
            br#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":4,"uri":"%FF%FE.bin"}]}"#
                .to_vec(),
        ),
        (
            "missing_bin.gltf",
            br#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":8,"uri":"nope.bin"}]}"#
                .to_vec(),
        ),
    ] {
        let path = write(dir.path(), name, &bytes);
        let m = load_gltf(&path, 30.0).unwrap_err().to_string();
        assert!(m.contains(name), "{m}");
    }
    let m = load_gltf(&dir.path().join("absent.glb"), 30.0)
        .unwrap_err()
        .to_string();
    assert!(m.contains("absent.glb"), "{m}");
    let (b, doc) = rich_scene();
    let m = load_gltf(&write_glb(dir.path(), &b, doc), 0.0)
        .unwrap_err()
        .to_string();
    assert!(m.contains("scene.glb"), "{m}");
}

// ---------------------------------------------------------------------------------------------
// Buffer URIs and the decoding budget
// ---------------------------------------------------------------------------------------------

/// A one-triangle .gltf in `dir` whose buffer is `uri` with `length` bytes.
fn gltf_with_uri(dir: &Path, name: &str, uri: &str, length: u64) -> PathBuf {
    let doc = json!({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": uri, "byteLength": length}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}]
    });
    write(dir, name, &serde_json::to_vec(&doc).unwrap())
}

fn triangle_bytes() -> Vec<u8> {
    QUAD[..3]
        .iter()
        .flatten()
        .flat_map(|f| f.to_le_bytes())
        .collect()
}

/// Runs `load_gltf` on another thread: a regression that opens a FIFO must fail the test, not
/// hang it.
fn load_within(path: &Path, seconds: u64) -> faceret::Result<Scene> {
    let (send, receive) = std::sync::mpsc::channel();
    let path = path.to_path_buf();
    std::thread::spawn(move || {
        let _ = send.send(load_gltf(&path, 30.0));
    });
    receive
        .recv_timeout(std::time::Duration::from_secs(seconds))
        .expect("load_gltf did not return: it blocked on the buffer")
}

#[test]
fn buffer_uris_must_name_regular_files_inside_the_gltf_folder() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("model");
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    write(&dir, "tri.bin", &triangle_bytes());
    let secret = write(root.path(), "secret.bin", &[7u8; 4321]);
    for uri in ["tri.bin", "./tri.bin", "sub/../tri.bin", "tri%2Ebin"] {
        let path = gltf_with_uri(&dir, "ok.gltf", uri, 36);
        let mesh = load_within(&path, 10).unwrap().mesh.unwrap();
        assert_eq!(mesh.positions, QUAD[..3].to_vec(), "{uri}");
    }
    let refused = [
        ("/etc/passwd", "leads outside the glTF's folder"),
        ("/dev/zero", "leads outside the glTF's folder"),
        ("../secret.bin", "leads outside the glTF's folder"),
        ("sub/../../secret.bin", "leads outside the glTF's folder"),
        ("file:///etc/passwd", "only data: URIs and relative paths"),
        (
            "http://localhost/a.bin",
            "only data: URIs and relative paths",
        ),
        ("sub", "not a regular file"),
        ("missing.bin", "cannot read 'missing.bin'"),
    ];
    for (uri, words) in refused {
        let path = gltf_with_uri(&dir, "bad.gltf", uri, 36);
        let m = load_within(&path, 10).unwrap_err().to_string();
        assert!(m.contains("bad.gltf") && m.contains(words), "{uri}: {m}");
        assert!(!m.contains("4321"), "the size of a file outside leaks: {m}");
    }
    let m = load_within(&gltf_with_uri(&dir, "short.gltf", "tri.bin", 100), 10)
        .unwrap_err()
        .to_string();
    assert!(m.contains("has 36 bytes, its byteLength says 100"), "{m}");
    // A byteLength far past the file is refused from its size, before anything is read.
    let m = load_within(&gltf_with_uri(&dir, "huge.gltf", "tri.bin", 1 << 40), 10)
        .unwrap_err()
        .to_string();
    assert!(m.contains("its byteLength says 1099511627776"), "{m}");
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&secret, dir.join("link.bin")).unwrap();
        let m = load_within(&gltf_with_uri(&dir, "link.gltf", "link.bin", 36), 10)
            .unwrap_err()
            .to_string();
        assert!(m.contains("a link that leads outside"), "{m}");
        let fifo = dir.join("fifo.bin");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if made.is_ok_and(|s| s.success()) {
            let m = load_within(&gltf_with_uri(&dir, "fifo.gltf", "fifo.bin", 36), 10)
                .unwrap_err()
                .to_string();
            assert!(m.contains("'fifo.bin' is not a regular file"), "{m}");
            // The main file itself, too.
            let m = load_within(&fifo.with_file_name("fifo.bin"), 10);
            assert!(m.is_err());
        }
    }
}

#[test]
fn a_gltf_path_that_is_not_a_regular_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("looks.glb");
    std::fs::create_dir(&folder).unwrap();
    let m = load_gltf(&folder, 30.0).unwrap_err().to_string();
    assert!(
        m.contains("looks.glb") && m.contains("not a regular file"),
        "{m}"
    );
}

/// `meshes` meshes that all reuse one 4-vertex accessor and one offset accessor, each naming
/// its target differently: the merged mesh would hold meshes² × 12 values.
fn reused_accessors(meshes: usize) -> (Builder, Value) {
    let mut b = Builder::default();
    let quad = b.vec3(&QUAD);
    let indices = b.u16s(&[0, 1, 2, 0, 2, 3]);
    let offsets = b.vec3(&[[0.0, 0.0, 1.0]; 4]);
    let doc = json!({
        "scenes": [{"nodes": (0..meshes).collect::<Vec<_>>()}],
        "nodes": (0..meshes).map(|m| json!({"mesh": m})).collect::<Vec<_>>(),
        "meshes": (0..meshes).map(|m| json!({
            "extras": {"targetNames": [format!("t{m}")]},
            "primitives": [{"attributes": {"POSITION": quad}, "indices": indices,
                            "targets": [{"POSITION": offsets}]}]
        })).collect::<Vec<_>>()
    });
    (b, doc)
}

#[test]
fn accessors_reused_over_and_over_are_refused_before_memory_grows() {
    let dir = tempfile::tempdir().unwrap();
    let (b, doc) = reused_accessors(100);
    let mesh = load_gltf(&write_glb(dir.path(), &b, doc), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    assert_eq!((mesh.vertex_count(), mesh.morph_targets.len()), (400, 100));
    // 3000 meshes: a file of ~0.4 MB whose merged mesh would hold 3000 × 12000 × 3 values
    // (430 MB); the budget is 2^25 values plus 16 per byte of the file.
    let (b, doc) = reused_accessors(3000);
    let path = write(
        dir.path(),
        "amplified.glb",
        &glb(&b.document(doc, None), &b.bin),
    );
    let size = std::fs::metadata(&path).unwrap().len();
    let m = load_gltf(&path, 30.0).unwrap_err().to_string();
    assert!(
        m.contains("amplified.glb") && m.contains("crafted file"),
        "{m}"
    );
    assert!(m.contains(&format!("a file of {size} bytes")), "{m}");
    let limit =
        faceret::io::gltf::BUDGET_FLOOR_VALUES + faceret::io::gltf::BUDGET_VALUES_PER_BYTE * size;
    assert!(
        m.contains(&format!("past {} million values", limit / 1_000_000)),
        "{m}"
    );
}
