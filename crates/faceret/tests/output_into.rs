//! `faceret::output::into` on a hand-made `.gltf`: a face mesh of two primitives (one buffer a
//! data URI, one a file beside it) under a turned, scaled, moved node, next to another mesh.
//! The face is found as the whole mesh, new targets land on both primitives in the node's local
//! space, the buffers are merged into one GLB, and the rest of the file is as it was.

use std::path::Path;

use faceret::io::gltf::load_gltf;
use faceret::output::into::{into_bytes, Avatar, IntoAnimation, IntoForm};
use faceret::{AnimationData, MorphTarget};
use serde_json::json;

/// Two quads (4 vertices, 2 triangles each) in local metres.
fn local_quads() -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let a = vec![
        [0.0, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.1, 0.1, 0.02],
        [0.0, 0.1, 0.0],
    ];
    let b = vec![
        [0.0, 0.12, 0.0],
        [0.1, 0.12, 0.01],
        [0.1, 0.2, 0.0],
        [0.0, 0.2, 0.03],
    ];
    (a, b)
}

fn bytes_of(points: &[[f32; 3]], indices: &[u16]) -> Vec<u8> {
    let mut out: Vec<u8> = points
        .iter()
        .flatten()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    out.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    out.extend([0u8; 4]);
    out
}

fn write_avatar(dir: &Path) -> std::path::PathBuf {
    let (a, b) = local_quads();
    let idx = [0u16, 1, 2, 0, 2, 3];
    let (ba, bb) = (bytes_of(&a, &idx), bytes_of(&b, &idx));
    std::fs::write(dir.join("second.bin"), &bb).unwrap();
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64_encode(&ba)
    );
    let accessor =
        |view: usize, count: usize, kind: &str, ctype: u32, bounds: Option<&[[f32; 3]]>| {
            let mut x =
                json!({"bufferView": view, "componentType": ctype, "count": count, "type": kind});
            if let Some(p) = bounds {
                let lo: Vec<f32> = (0..3)
                    .map(|k| p.iter().map(|v| v[k]).fold(f32::INFINITY, f32::min))
                    .collect();
                let hi: Vec<f32> = (0..3)
                    .map(|k| p.iter().map(|v| v[k]).fold(f32::NEG_INFINITY, f32::max))
                    .collect();
                x["min"] = json!(lo);
                x["max"] = json!(hi);
            }
            x
        };
    let half = std::f32::consts::FRAC_1_SQRT_2;
    let doc = json!({
        "asset": {"version": "2.0", "generator": "hand"},
        "extras": {"author": "test"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [
            {"name": "FaceNode", "mesh": 0, "translation": [1.0, 2.0, 3.0],
             "rotation": [0.0, half, 0.0, half], "scale": [2.0, 2.0, 2.0]},
            {"name": "Prop", "mesh": 1}
        ],
        "meshes": [
            {"name": "Face", "primitives": [
                {"attributes": {"POSITION": 0}, "indices": 1},
                {"attributes": {"POSITION": 2}, "indices": 3}
            ]},
            {"name": "Prop", "primitives": [{"attributes": {"POSITION": 0}, "indices": 1}],
             "extras": {"note": "shares the face's first accessor"}}
        ],
        "accessors": [
            accessor(0, 4, "VEC3", 5126, Some(&a)),
            accessor(1, 6, "SCALAR", 5123, None),
            accessor(2, 4, "VEC3", 5126, Some(&b)),
            accessor(3, 6, "SCALAR", 5123, None)
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 12},
            {"buffer": 1, "byteOffset": 0, "byteLength": 48},
            {"buffer": 1, "byteOffset": 48, "byteLength": 12}
        ],
        "buffers": [
            {"uri": uri, "byteLength": ba.len()},
            {"uri": "second.bin", "byteLength": bb.len()}
        ]
    });
    let path = dir.join("avatar.gltf");
    std::fs::write(&path, serde_json::to_vec_pretty(&doc).unwrap()).unwrap();
    path
}

fn base64_encode(data: &[u8]) -> String {
    const T: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for k in 0..4 {
            if k <= c.len() {
                s.push(T[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[test]
fn new_targets_land_on_every_primitive_in_local_space() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_avatar(dir.path());
    let avatar = Avatar::load(&path).unwrap();
    assert_eq!(avatar.referenced_files().len(), 1, "second.bin");
    // The bundle knows the face in centimetres, shifted: B = 100 · local + (5, 0, 0).
    let (a, b) = local_quads();
    let b_rest: Vec<[f32; 3]> = a
        .iter()
        .chain(&b)
        .map(|p| [100.0 * p[0] + 5.0, 100.0 * p[1], 100.0 * p[2]])
        .collect();
    let face = avatar.find_face(&b_rest, None).unwrap();
    assert_eq!(face.name, "Face");
    assert_eq!(face.spans.len(), 2);
    assert_eq!(face.nodes, vec![0]);
    // B is fitted to the face as the reader places it: the node scales the local metres by 2.
    assert!(
        (face.fit.similarity.scale - 0.02).abs() < 1e-7,
        "{:?}",
        face.fit
    );
    // One new target: every vertex moves +1 cm in B's x.
    let target = MorphTarget {
        name: "push".into(),
        deltas: vec![[1.0, 0.0, 0.0]; 8],
    };
    let normals = vec![vec![[0.0; 3]; 8]];
    let weights = [0.0f32, 0.5, 1.0];
    let anim = IntoAnimation {
        name: "take",
        fps: 30.0,
        frames: 3,
        form: IntoForm::Targets {
            targets: std::slice::from_ref(&target),
            normal_offsets: &normals,
            weights: &weights,
            step: false,
        },
    };
    let (bytes, report) = into_bytes(&avatar, &face, &anim).unwrap();
    assert_eq!(report.added_targets, 1);
    let out = dir.path().join("out.glb");
    std::fs::write(&out, &bytes).unwrap();
    // Read back: the target in world space is the node's linear part on 0.01 m of local x:
    // turned 90° about y (x → -z) and scaled 2: (0, 0, -0.02) on both primitives' vertices.
    let scene = load_gltf(&out, 30.0).unwrap();
    let mesh = scene.mesh.unwrap();
    let push = mesh
        .morph_targets
        .iter()
        .find(|t| t.name == "push")
        .unwrap();
    for d in &push.deltas[..8] {
        assert!(
            d[0].abs() < 1e-6 && d[1].abs() < 1e-6 && (d[2] + 0.02).abs() < 1e-6,
            "{d:?}"
        );
    }
    // The prop (which shares the face's first accessor, as a separate mesh) is untouched.
    assert!(push.deltas[8..].iter().all(|d| *d == [0.0; 3]));
    let anim = scene.animations.iter().find(|a| a.name == "take").unwrap();
    let w = anim.frame_weights(2).unwrap();
    let AnimationData::Weights { names, .. } = &anim.data else {
        panic!()
    };
    assert_eq!(w[names.iter().position(|n| n == "push").unwrap()], 1.0);
    // One buffer, no URIs; extras and the prop's mesh as they were.
    let json = avatar_json(&bytes);
    assert_eq!(json["buffers"].as_array().unwrap().len(), 1);
    assert!(json["buffers"][0].get("uri").is_none());
    assert_eq!(json["extras"], avatar.json()["extras"]);
    assert_eq!(json["meshes"][1], avatar.json()["meshes"][1]);
    assert_eq!(json["meshes"][0]["extras"]["targetNames"], json!(["push"]));
}

fn avatar_json(bytes: &[u8]) -> serde_json::Value {
    let n = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    serde_json::from_slice(&bytes[20..20 + n]).unwrap()
}

#[test]
fn a_face_of_another_shape_or_order_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_avatar(dir.path());
    let avatar = Avatar::load(&path).unwrap();
    let (a, b) = local_quads();
    let mut shuffled: Vec<[f32; 3]> = a.iter().chain(&b).copied().collect();
    shuffled.swap(0, 5);
    let e = avatar.find_face(&shuffled, None).unwrap_err().to_string();
    assert!(
        e.contains("'Face' has the bundle's 8 target vertices but not its shape"),
        "{e}"
    );
    let e = avatar
        .find_face(&shuffled[..5], None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no mesh has the bundle's target character's 5 vertices"),
        "{e}"
    );
    assert!(
        e.contains("Face (8 vertices)") && e.contains("Face#0 (4 vertices)"),
        "{e}"
    );
    // One primitive alone can be the face.
    let face = avatar.find_face(&b, Some("Face#1")).unwrap();
    assert_eq!(face.spans.len(), 1);
    assert_eq!(face.spans[0].primitive, 1);
}

/// The Khronos validator's error count for `file`, or None when it is not installed here
/// (`scripts/setup.sh` installs it; CI requires it with `FACERET_REQUIRE_VALIDATOR=1`).
fn validator_errors(file: &Path) -> Option<u64> {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let installed = repo.join("tests/node_modules/gltf-validator").is_dir();
    let out = std::process::Command::new("node")
        .arg(repo.join("tests/validate_gltf.mjs"))
        .arg(file)
        .output();
    let Some(out) = out.ok().filter(|_| installed) else {
        let required = std::env::var("FACERET_REQUIRE_VALIDATOR").as_deref() == Ok("1");
        assert!(
            !required,
            "the glTF validator is not installed (cd tests && npm ci)"
        );
        eprintln!("note: the glTF validator is not installed: not checked");
        return None;
    };
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    report["numErrors"].as_u64()
}

/// An avatar whose face has a morph target stored as an accessor without `bufferView` (all
/// zeros, as Ready Player Me writes its eyes' targets): the rig form drives it, and the output
/// keeps it as it was, valid glTF.
#[test]
fn targets_without_buffer_views_come_out_valid() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_avatar(dir.path());
    let mut doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let zeros = json!({"componentType": 5126, "count": 4, "type": "VEC3",
                       "min": [0.0, 0.0, 0.0], "max": [0.0, 0.0, 0.0]});
    let accessors = doc["accessors"].as_array_mut().unwrap();
    accessors.push(zeros);
    let zeros = accessors.len() - 1;
    for primitive in doc["meshes"][0]["primitives"].as_array_mut().unwrap() {
        primitive["targets"] = json!([{"POSITION": zeros}]);
    }
    doc["meshes"][0]["extras"] = json!({"targetNames": ["eyeLookUpLeft"]});
    std::fs::write(&path, serde_json::to_vec(&doc).unwrap()).unwrap();
    let before = validator_errors(&path);

    let avatar = Avatar::load(&path).unwrap();
    let (a, b) = local_quads();
    let b_rest: Vec<[f32; 3]> = a.iter().chain(&b).copied().collect();
    let face = avatar.find_face(&b_rest, None).unwrap();
    let weights = [0.0f32, 0.5, 1.0];
    let anim = IntoAnimation {
        name: "take",
        fps: 30.0,
        frames: 3,
        form: IntoForm::Rig { weights: &weights },
    };
    let (bytes, report) = into_bytes(&avatar, &face, &anim).unwrap();
    assert_eq!(report.driven, vec![("Face".to_string(), 1)]);
    let out = dir.path().join("out.glb");
    std::fs::write(&out, &bytes).unwrap();

    let json = avatar_json(&bytes);
    assert!(json["accessors"][zeros].get("bufferView").is_none());
    let scene = load_gltf(&out, 30.0).unwrap();
    let mesh = scene.mesh.unwrap();
    assert_eq!(mesh.morph_targets[0].name, "eyeLookUpLeft");
    assert!(mesh.morph_targets[0].deltas.iter().all(|d| *d == [0.0; 3]));
    let take = scene.animations.iter().find(|a| a.name == "take").unwrap();
    assert_eq!(take.frame_weights(2).unwrap(), [1.0]);
    if let (Some(before), Some(after)) = (before, validator_errors(&out)) {
        assert_eq!(before, 0, "the avatar made here is valid glTF");
        assert_eq!(after, 0, "the output is valid glTF");
    }
}
