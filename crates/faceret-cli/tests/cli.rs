//! The `faceret` binary as a user runs it: JSON keys, text output, and errors that name the file.

use std::process::Output;

use serde_json::Value;

mod common;
use common::faceret;

fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

#[test]
fn inspect_demo_rig_lists_morph_targets_and_animation() {
    let v = json_of(&faceret(&[
        "inspect",
        "models/demo/source_anim.glb",
        "--json",
    ]));
    for key in [
        "vertices",
        "triangles",
        "parts",
        "morph_targets",
        "animations",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    let vertices = v["vertices"].as_u64().unwrap();
    assert!((3000..3600).contains(&vertices), "{vertices}");
    let targets: Vec<&str> = v["morph_targets"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for name in ["jawOpen", "mouthSmile_L", "eyeBlink_R", "mouthPucker"] {
        assert!(targets.contains(&name), "{name} not in {targets:?}");
    }
    let anim = &v["animations"][0];
    assert!(anim["frames"].as_u64().unwrap() > 30);
    assert_eq!(anim["fps"].as_f64().unwrap(), 30.0);
}

#[test]
fn tables_json_has_88_landmarks_and_region_sizes() {
    let v = json_of(&faceret(&[
        "tables",
        "models/demo/target_rig.glb",
        "--landmarks",
        "models/demo/target_landmarks.json",
        "--json",
    ]));
    let landmarks = v["landmarks"].as_array().unwrap();
    let sizes: Vec<u64> = v["region_sizes"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    assert_eq!(landmarks.len(), 88);
    assert_eq!(sizes.len(), 88);
    assert!(sizes.iter().all(|&s| s > 0));
    assert_eq!(sizes.iter().sum::<u64>(), v["vertices"].as_u64().unwrap());
}

#[test]
fn text_output_lists_every_landmark() {
    let out = faceret(&[
        "tables",
        "models/demo/source_rig.glb",
        "--landmarks",
        "models/demo/source_landmarks.json",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("88 landmarks") && text.contains("forehead_centre") && text.contains("chin")
    );
}

#[test]
fn broken_inputs_name_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("broken.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
    let out = faceret(&["inspect", obj.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.obj:4"), "{err}");

    let glb = dir.path().join("empty.glb");
    std::fs::write(&glb, b"glTF\x02\x00\x00\x00").unwrap();
    let out = faceret(&["inspect", glb.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("empty.glb"));

    let lm = dir.path().join("past.json");
    let mut indices: Vec<u32> = (0..68).collect();
    indices[3] = 1_000_000;
    std::fs::write(
        &lm,
        serde_json::json!({"scheme": "ibug68", "indices": indices}).to_string(),
    )
    .unwrap();
    let out = faceret(&[
        "tables",
        "models/demo/source_rig.glb",
        "--landmarks",
        lm.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("past.json") && err.contains("1000000"),
        "{err}"
    );
}

#[test]
fn unknown_file_types_are_refused() {
    let out = faceret(&["inspect", "Cargo.toml"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown file type"));
}
