//! Regression tests of the hardening findings on the Rust side. Issue 11: strict manifests
//! and landmark files (the cases shared with the Python tests in tests/fixtures/strict/), the
//! neighbour-count limit of the tables, huge OBJ indices, and the fuzz corpora: every seed is a
//! valid file of its reader and every saved reproducer (fuzz/regressions/) runs without a panic.
//! Issue 18: the one URI resolver of buffers and images (nothing outside the glTF's folder, no
//! special file), every reader refusing special files without blocking, the OBJ part limit and
//! byte order mark, the retarget options' limits, the bundle's checksums. The CLI's side is in
//! crates/faceret-cli/tests/hardening.rs.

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

// ---------------------------------------------------------------------------------------------
// Issue 18
// ---------------------------------------------------------------------------------------------

use std::process::Command;
use std::sync::mpsc;
use std::time::Duration;

use faceret::io::uri::{read_uri, Wanted};

/// `f()` on another thread, which must finish within a minute: a reader that blocks on a FIFO
/// fails the test instead of hanging the suite. (Not a timing assertion: only a hang fails.)
fn finishes<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|_| panic!("{what}: still reading after a minute (blocked on a FIFO?)"))
}

fn mkfifo(path: &Path) {
    assert!(Command::new("mkfifo").arg(path).status().unwrap().success());
}

/// A folder with a regular file, a FIFO, a symlink to a file outside it and one to /dev/zero,
/// next to a secret file outside it.
fn uri_folder() -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let folder = t.path().join("avatar");
    std::fs::create_dir_all(folder.join("sub")).unwrap();
    std::fs::write(folder.join("sub/skin.png"), b"\x89PNG-skin").unwrap();
    let secret = t.path().join("secret.txt");
    std::fs::write(&secret, b"root:x:0:0 the secret").unwrap();
    mkfifo(&folder.join("pipe.png"));
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&secret, folder.join("secret.png")).unwrap();
        std::os::unix::fs::symlink("/dev/zero", folder.join("zero.png")).unwrap();
    }
    (t, folder)
}

#[test]
fn the_uri_resolver_reads_only_regular_files_inside_the_gltfs_folder() {
    let (_t, folder) = uri_folder();
    let image = Wanted::AtMost(1 << 20);
    let ok = read_uri("sub/skin%2Epng", &folder, image).unwrap();
    assert_eq!(ok.bytes, b"\x89PNG-skin");
    assert!(ok.file.unwrap().ends_with("sub/skin.png"));
    let refused = [
        ("/etc/passwd", "leads outside"),
        ("../secret.txt", "leads outside"),
        ("..%2Fsecret.txt", "leads outside"),
        ("sub/..%2F..%2Fsecret.txt", "leads outside"),
        ("%2Fetc%2Fpasswd", "leads outside"),
        ("/proc/self/environ", "leads outside"),
        ("file:///etc/passwd", "is not read"),
        ("secret.png", "link that leads outside"),
        ("zero.png", "link that leads outside"),
        ("pipe.png", "not a regular file"),
        ("sub", "not a regular file"),
        ("%+1", "cannot read"),
    ];
    for (uri, words) in refused {
        let folder = folder.clone();
        let got = finishes(uri, move || read_uri(uri, &folder, Wanted::AtMost(1 << 20)));
        let e = got.expect_err(uri);
        assert!(e.contains(words), "{uri}: {e}");
        assert!(!e.contains("the secret"), "{uri}: {e}");
    }
    // A buffer gets exactly its byteLength; an image no more than it is allowed.
    let b = read_uri("sub/skin.png", &folder, Wanted::Exactly(4)).unwrap();
    assert_eq!(b.bytes, b"\x89PNG");
    assert!(read_uri("sub/skin.png", &folder, Wanted::Exactly(99)).is_err());
    let e = read_uri("sub/skin.png", &folder, Wanted::AtMost(3)).unwrap_err();
    assert!(e.contains("more than the 3 read"), "{e}");
    let data = read_uri("data:image/png;base64,AQID", &folder, image).unwrap();
    assert_eq!((data.bytes, data.file), (vec![1, 2, 3], None));
}

/// Issue 18's reproduction: `faceret run talk.glb --into avatar.gltf` copied whatever an image
/// URI named (`/etc/passwd`) into its output. `--into`'s reader now resolves every URI with
/// the reader's resolver, and refuses the file.
#[test]
fn an_avatar_whose_images_or_buffers_point_outside_is_refused() {
    let fixture = repo().join("tests/fixtures/avatar_tiny");
    let (_t, folder) = uri_folder();
    for name in ["avatar.gltf", "avatar.bin", "avatar_skin.png"] {
        std::fs::copy(fixture.join(name), folder.join(name)).unwrap();
    }
    let gltf = folder.join("avatar.gltf");
    let original = std::fs::read_to_string(&gltf).unwrap();
    assert!(faceret::output::into::Avatar::load(&gltf).is_ok());
    let cases = [
        (
            r#""uri": "avatar_skin.png""#,
            r#""uri": "/etc/passwd""#,
            "image 0",
        ),
        (
            r#""uri": "avatar_skin.png""#,
            r#""uri": "secret.png""#,
            "image 0",
        ),
        (
            r#""uri": "avatar_skin.png""#,
            r#""uri": "zero.png""#,
            "image 0",
        ),
        (
            r#""uri": "avatar_skin.png""#,
            r#""uri": "pipe.png""#,
            "image 0",
        ),
        (
            r#""uri": "avatar.bin""#,
            r#""uri": "..%2Fsecret.txt""#,
            "buffer",
        ),
    ];
    for (from, to, words) in cases {
        let text = original.replace(from, to);
        assert_ne!(text, original, "{from}");
        std::fs::write(&gltf, text).unwrap();
        let path = gltf.clone();
        let e = finishes(to, move || {
            faceret::output::into::Avatar::load(&path).map(|_| ())
        })
        .expect_err(to)
        .to_string();
        assert!(e.contains("avatar.gltf") && e.contains(words), "{to}: {e}");
        assert!(
            !e.contains("the secret") && !e.contains("root:x"),
            "{to}: {e}"
        );
    }
}

/// Issue 18: a symlink to /dev/zero as an OBJ, CSV, landmark file or manifest filled memory; a
/// FIFO hung the reader. Every reader refuses both in one line naming the file.
#[cfg(unix)]
#[test]
fn every_reader_refuses_special_files_without_blocking() {
    let t = tempfile::tempdir().unwrap();
    let names = ["face.obj", "take.csv", "landmarks.json", "rig.glb"];
    for name in names {
        for special in ["zero", "fifo"] {
            let path = t.path().join(format!("{special}_{name}"));
            if special == "zero" {
                std::os::unix::fs::symlink("/dev/zero", &path).unwrap();
            } else {
                mkfifo(&path);
            }
            let shown = path.display().to_string();
            let e = finishes(&shown, move || {
                if name.ends_with(".json") {
                    faceret::landmarks::LandmarkFile::load(&path).map(|_| ())
                } else {
                    faceret::io::load_scene(&path, 30.0).map(|_| ())
                }
            })
            .expect_err(&shown)
            .to_string();
            assert!(
                e.starts_with(&shown) && e.contains("not a regular file"),
                "{e}"
            );
        }
    }
    // A bundle whose manifest is a FIFO, and one whose landmark file links to /dev/zero.
    let fifo_bundle = t.path().join("fifo_bundle");
    std::fs::create_dir(&fifo_bundle).unwrap();
    mkfifo(&fifo_bundle.join("faceret.json"));
    let dir = fifo_bundle.clone();
    let e = finishes("a FIFO faceret.json", move || {
        faceret::bundle::Bundle::load(&dir).map(|_| ())
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("faceret.json: not a regular file"), "{e}");
    let bundle = t.path().join("bundle");
    std::fs::create_dir(&bundle).unwrap();
    for e in std::fs::read_dir(repo().join("tests/fixtures/engine_tiny")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, bundle.join(p.file_name().unwrap())).unwrap();
    }
    std::fs::remove_file(bundle.join("a_landmarks.json")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", bundle.join("a_landmarks.json")).unwrap();
    let e = faceret::bundle::Bundle::load(&bundle)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a_landmarks.json: not a regular file") && !e.contains("missing"),
        "{e}"
    );
}

/// Issue 18: an OBJ with 400,000 `g` lines (7 MB) took 1.4 GB in `faceret inspect`; the reader
/// now stops at [`MAX_PARTS`] parts, with the line. A byte order mark was taken as part of the
/// first keyword (`face refers to vertex 3 but the file has 2 vertices`).
#[test]
fn obj_parts_are_limited_and_a_byte_order_mark_is_skipped() {
    use faceret::io::obj::{parse_obj, MAX_PARTS};
    let path = Path::new("groups.obj");
    let mut text = String::from("v 0 0 0\nv 1 0 0\nv 0 1 0\n");
    for g in 0..MAX_PARTS {
        text += &format!("g g{g}\nf 1 2 3\n");
    }
    assert_eq!(parse_obj(&text, path).unwrap().parts.len(), MAX_PARTS);
    text += "g one_too_many\nf 1 2 3\n";
    let e = parse_obj(&text, path).unwrap_err().to_string();
    let line = 3 + 2 * MAX_PARTS + 2;
    assert!(
        e.starts_with(&format!("groups.obj:{line}: more than {MAX_PARTS} parts")),
        "{e}"
    );
    let bom = "\u{feff}v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    assert_eq!(parse_obj(bom, path).unwrap().vertex_count(), 3);
}

/// Issue 18: `--batch 100000000` aborted allocating 388 GB; `--threads 100000` crashed.
#[test]
fn retarget_options_past_their_limits_are_refused() {
    use faceret::retarget::{MAX_BATCH, MAX_THREADS};
    use faceret::{RetargetOptions, Retargeter};
    let fixture = repo().join("tests/fixtures/engine_tiny");
    for (threads, max_batch) in [
        (MAX_THREADS + 1, 8),
        (1, MAX_BATCH + 1),
        (0, 8),
        (1, 100_000_000),
    ] {
        let options = RetargetOptions {
            backend: faceret::Backend::Native,
            threads,
            max_batch,
            ..RetargetOptions::default()
        };
        let e = Retargeter::load(&fixture, options).unwrap_err().to_string();
        assert!(e.contains("must be 1 to"), "{threads} {max_batch}: {e}");
    }
}

/// Issue 18: 87 of 100 bit flips in model.onnx loaded silently. A bundle with `checksums`
/// (every one export writes, and the committed ones) refuses a changed file, naming it; one
/// without loads as before.
#[test]
fn a_changed_bundle_file_is_refused_by_its_checksum() {
    let t = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(repo().join("tests/fixtures/engine_tiny")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, t.path().join(p.file_name().unwrap())).unwrap();
    }
    let manifest = faceret::bundle::Bundle::load(t.path()).unwrap().manifest;
    assert!(manifest["checksums"]["model.onnx"].is_string());
    let model = t.path().join("model.onnx");
    let mut bytes = std::fs::read(&model).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x10;
    std::fs::write(&model, &bytes).unwrap();
    let e = faceret::bundle::Bundle::load(t.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("model.onnx: its SHA-256 is") && e.contains("changed or was damaged"),
        "{e}"
    );
    // Without checksums (an older export) it loads: the damage then shows, or not, later.
    let path = t.path().join("faceret.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("checksums");
    std::fs::write(&path, v.to_string()).unwrap();
    bytes[at] ^= 0x10;
    std::fs::write(&model, &bytes).unwrap();
    assert!(faceret::bundle::Bundle::load(t.path()).is_ok());
    // A checksum list that leaves a file out is refused.
    v["checksums"] = serde_json::json!({"model.onnx": format!("sha256:{}", faceret::bundle::sha256_of(&model).unwrap())});
    std::fs::write(&path, v.to_string()).unwrap();
    let e = faceret::bundle::Bundle::load(t.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("'checksums' lists no 'a_rest.glb'"), "{e}");
}

/// Issue 18: a million coincident vertices tied every landmark everywhere, and the tables kept
/// a tie list per vertex and a hop array per landmark (936 MB for an 8 MB OBJ). The ties are
/// now broken one landmark at a time; the result is the rule's (fewest hops, then the lower
/// landmark index), checked here against the rule written out.
#[test]
fn ties_are_broken_by_hops_then_by_index() {
    use faceret::tables::{adjacency_lists, assign_regions, hop_distances};
    // a strip of 12 vertices, all at one point but two; landmarks at 0, 5, 11 and on the two
    let mut positions = vec![[0.0f32; 3]; 12];
    positions[3] = [1.0, 0.0, 0.0];
    positions[8] = [1.0, 0.0, 0.0];
    let edges: Vec<(u32, u32)> = (0..11).map(|i| (i, i + 1)).collect();
    let landmarks = [0u32, 5, 11, 3, 8];
    let got = assign_regions(&positions, &edges, &landmarks);
    let adjacency = adjacency_lists(12, &edges);
    let hops: Vec<Vec<u32>> = landmarks
        .iter()
        .map(|&l| hop_distances(&adjacency, l))
        .collect();
    for (v, p) in positions.iter().enumerate() {
        let at = |k: usize| positions[landmarks[k] as usize] == *p;
        let want = (0..landmarks.len())
            .filter(|&k| at(k))
            .min_by_key(|&k| (hops[k][v], k))
            .unwrap();
        assert_eq!(got[v] as usize, want, "vertex {v}");
    }
}
