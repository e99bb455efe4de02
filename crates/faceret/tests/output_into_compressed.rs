//! `faceret::output::into` on compressed avatars: KHR_mesh_quantization (16-bit positions, a
//! skinned face dequantised through its inverse bind matrices) and EXT_meshopt_compression
//! (every buffer view compressed, the animation too). New morph targets are float accessors in
//! each primitive's data space, so that reading the output again gives the intended motion in
//! the placed (bind-pose world) space; the compressed bytes are kept as they were; the avatar's
//! own weight animation of the face gets zeros for the new targets and plays as before.

use std::path::{Path, PathBuf};

use faceret::io::gltf::load_gltf;
use faceret::output::into::{into_bytes, Avatar, IntoAnimation, IntoForm};
use faceret::output::similarity::Similarity;
use faceret::{AnimationData, MorphTarget};
use nalgebra::{Matrix3, Vector3};
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

/// The JSON and binary chunk of a GLB.
fn split(bytes: &[u8]) -> (Value, Vec<u8>) {
    let n = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let json = serde_json::from_slice(&bytes[20..20 + n]).unwrap();
    let at = 20 + n;
    let len = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    (json, bytes[at + 8..at + 8 + len].to_vec())
}

/// The stored bytes of buffer view `v` (of its meshopt-compressed data when it has some).
fn stored(json: &Value, bin: &[u8], v: usize) -> Vec<u8> {
    let view = &json["bufferViews"][v];
    let at = view
        .get("extensions")
        .and_then(|e| e.get("EXT_meshopt_compression"))
        .unwrap_or(view);
    assert_eq!(at["buffer"], 0, "view {v}: in the binary chunk");
    let offset = at.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize;
    let length = at["byteLength"].as_u64().unwrap() as usize;
    bin[offset..offset + length].to_vec()
}

/// B as a bundle would know the face: in centimetres, turned and moved.
fn bundle_space() -> Similarity {
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    Similarity {
        scale: 100.0,
        rotation: Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        translation: Vector3::new(3.0, -150.0, 7.0),
    }
}

fn check(file: &Path, face_mesh: &str) {
    let avatar = Avatar::load(file).unwrap();
    let placed = avatar.placed().clone();
    let head = faceret::io::region::pieces(&placed)
        .into_iter()
        .find(|p| p.name == face_mesh)
        .unwrap();
    let region = faceret::io::region::select_piece(&placed, &head).unwrap();
    let to_b = bundle_space();
    let b_rest: Vec<[f32; 3]> = region
        .mesh
        .positions
        .iter()
        .map(|&p| to_b.apply(p))
        .collect();
    let face = avatar.find_face(&b_rest, None).unwrap();
    assert_eq!(face.name, face_mesh);
    assert!(face.fit.relative_residual() < 1e-6, "{:?}", face.fit);
    // A smooth field of offsets in B's space (cm).
    let deltas: Vec<[f32; 3]> = b_rest
        .iter()
        .map(|p| [0.3 * (0.2 * p[1]).sin(), 0.2, -0.1 * (0.1 * p[0]).cos()])
        .collect();
    let target = MorphTarget {
        name: "faceret_test".into(),
        deltas: deltas.clone(),
    };
    let normals = vec![vec![[0.0f32; 3]; deltas.len()]];
    let weights = [0.0f32, 1.0];
    let anim = IntoAnimation {
        name: "test",
        fps: 10.0,
        frames: 2,
        form: IntoForm::Targets {
            targets: std::slice::from_ref(&target),
            normal_offsets: &normals,
            weights: &weights,
            step: false,
        },
    };
    let (bytes, report) = into_bytes(&avatar, &face, &anim).unwrap();
    assert_eq!(report.added_targets, 1);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.glb");
    std::fs::write(&out, &bytes).unwrap();

    // Read back: the new target, placed, is B's offsets carried by the similarity.
    let scene = load_gltf(&out, 10.0).unwrap();
    let mesh = scene.mesh.clone().unwrap();
    let new = mesh
        .morph_targets
        .iter()
        .find(|t| t.name == "faceret_test")
        .expect("the new target");
    let s = &face.fit.similarity;
    let mut worst = 0.0f32;
    for (i, &v) in region.to_full.iter().enumerate() {
        let want = s.offset(deltas[i]);
        let got = new.deltas[v as usize];
        worst = (0..3).fold(worst, |w, k| w.max((got[k] - want[k]).abs()));
    }
    // The offsets are ~3 mm; f32 through the node and bind matrices.
    assert!(
        worst < 1e-7,
        "{}: placed offsets off by {worst} m",
        file.display()
    );
    assert_eq!(mesh.positions, placed.positions, "the rest is as it was");

    // The input's stored bytes (compressed or not) are all in the output, unchanged.
    let (before, bin_before) = split(&std::fs::read(file).unwrap());
    let (after, bin_after) = split(&bytes);
    let views = before["bufferViews"].as_array().unwrap().len();
    for v in 0..views {
        let was = stored(&before, &bin_before, v);
        assert_eq!(stored(&after, &bin_after, v), was, "buffer view {v}");
    }
    assert_eq!(before["extensionsRequired"], after["extensionsRequired"]);

    // The avatar's own animations play as before; their face channels hold zeros for the new
    // target.
    let (old_scene, new_scene) = (load_gltf(file, 10.0).unwrap(), scene);
    for old in &old_scene.animations {
        let new = new_scene
            .animations
            .iter()
            .find(|a| a.name == old.name)
            .unwrap();
        let (
            AnimationData::Weights {
                names: n0,
                values: v0,
            },
            AnimationData::Weights {
                names: n1,
                values: v1,
            },
        ) = (&old.data, &new.data)
        else {
            panic!("weights");
        };
        let extra = n1.iter().position(|n| n == "faceret_test");
        let kept: Vec<usize> = (0..n1.len()).filter(|&i| Some(i) != extra).collect();
        assert_eq!(
            kept.iter().map(|&i| &n1[i]).collect::<Vec<_>>(),
            n0.iter().collect::<Vec<_>>()
        );
        for (row0, row1) in v0.chunks_exact(n0.len()).zip(v1.chunks_exact(n1.len())) {
            let row1_kept: Vec<f32> = kept.iter().map(|&i| row1[i]).collect();
            assert_eq!(row0, &row1_kept[..]);
            if let Some(e) = extra {
                assert_eq!(row1[e], 0.0);
            }
        }
    }
}

#[test]
fn quantised_avatar() {
    check(&fixtures().join("avatar_tiny/avatar_quantized.glb"), "Head");
    check(&fixtures().join("avatar_quantized.glb"), "AvatarHead");
}

#[test]
fn meshopt_avatar() {
    check(&fixtures().join("avatar_tiny/avatar_meshopt.glb"), "Head");
    // meshopt after a WebP texture (required), the face's own weight animation compressed too.
    check(&fixtures().join("avatar_anime.glb"), "AvatarHead");
}
