//! Bad bundles and bad calls are errors that name the file and the problem, never panics.

use std::path::{Path, PathBuf};

use faceret::bundle::Bundle;
use faceret::{Backend, Error, RetargetOptions, Retargeter};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny")
}

/// A copy of the fixture bundle in a temporary folder.
/// A copy of the fixture to damage: without the manifest's checksums, so that each test sees
/// the check it is about (the checksums' own test is in hardening.rs).
fn copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(fixture()).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.path().join(p.file_name().unwrap())).unwrap();
    }
    edit_manifest(dir.path(), |v| {
        v.as_object_mut().unwrap().remove("checksums");
    });
    dir
}

fn edit_manifest(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join("faceret.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
}

fn load_error(dir: &Path) -> Error {
    match Retargeter::load(dir, RetargetOptions::default()) {
        Ok(_) => panic!("{} loaded", dir.display()),
        Err(e) => e,
    }
}

fn load_err(dir: &Path) -> String {
    load_error(dir).to_string()
}

#[test]
fn unknown_format_or_version_is_refused() {
    let d = copy();
    edit_manifest(d.path(), |v| v["version"] = 2.into());
    let e = load_err(d.path());
    assert!(e.contains("faceret.json") && e.contains("version 2"), "{e}");

    let d = copy();
    edit_manifest(d.path(), |v| v["format"] = "something-else".into());
    let e = load_err(d.path());
    assert!(e.contains("unknown format 'something-else'"), "{e}");

    let d = copy();
    std::fs::write(d.path().join("faceret.json"), "{ not json").unwrap();
    let e = load_err(d.path());
    assert!(
        e.contains("faceret.json") && e.contains("not valid JSON"),
        "{e}"
    );
}

#[test]
fn missing_files_are_named() {
    let d = copy();
    std::fs::remove_file(d.path().join("b_rest.glb")).unwrap();
    let e = load_err(d.path());
    assert!(e.contains("b_rest.glb") && e.contains("missing"), "{e}");

    let d = copy();
    std::fs::remove_file(d.path().join("faceret.json")).unwrap();
    let e = load_err(d.path());
    assert!(
        e.contains("faceret.json") && e.contains("not a faceret model bundle"),
        "{e}"
    );

    let e = load_err(&d.path().join("nope"));
    assert!(
        e.contains("nope") && e.contains("no such model bundle"),
        "{e}"
    );
}

#[test]
fn vertex_counts_must_match_the_manifest() {
    let d = copy();
    edit_manifest(d.path(), |v| v["characters"]["a"]["vertices"] = 3311.into());
    let error = load_error(d.path());
    assert!(
        matches!(
            &error,
            Error::VertexCount { context, got: 324, expected: 3311, character, .. }
                if context.ends_with("a_rest.glb") && character.contains("characters.a.vertices")
        ),
        "{error:?}"
    );
    let e = error.to_string();
    assert!(
        e.contains("a_rest.glb") && e.contains("324 vertices") && e.contains("3311"),
        "{e}"
    );
}

#[test]
fn paths_outside_the_bundle_are_refused() {
    let d = copy();
    edit_manifest(d.path(), |v| v["model"] = "../model.onnx".into());
    let e = load_err(d.path());
    assert!(e.contains("inside the bundle folder"), "{e}");
}

#[test]
fn a_broken_model_or_landmark_file_is_an_error() {
    let d = copy();
    std::fs::write(d.path().join("model.onnx"), b"not an onnx file").unwrap();
    let e = load_err(d.path());
    assert!(e.contains("model.onnx"), "{e}");

    let d = copy();
    std::fs::write(
        d.path().join("a_landmarks.json"),
        r#"{"scheme": "ibug68", "indices": [1, 2, 3]}"#,
    )
    .unwrap();
    let e = load_err(d.path());
    assert!(
        e.contains("a_landmarks.json") && e.contains("expected 68"),
        "{e}"
    );
}

#[test]
fn a_model_without_the_bundle_interface_is_refused() {
    let d = copy();
    std::fs::copy(
        fixture().join("../engine_wrong_interface.onnx"),
        d.path().join("model.onnx"),
    )
    .unwrap();
    let e = load_err(d.path());
    assert!(
        e.contains("model.onnx") && e.contains("has no input"),
        "{e}"
    );
}

#[test]
fn wrong_sizes_are_errors_not_panics() {
    let mut r = Retargeter::load(fixture(), RetargetOptions::default()).unwrap();
    let (vi, vo) = (r.source_vertex_count(), r.target_vertex_count());
    let src = r.source().rest.positions.clone();
    let mut out = vec![[0.0f32; 3]; vo];

    let e = r.retarget_frame_into(&src[..vi - 1], &mut out).unwrap_err();
    assert!(
        matches!(
            e,
            Error::VertexCount {
                got: 323,
                expected: 324,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        e.to_string().contains("the source frame has 323 vertices")
            && e.to_string().contains("a_rest.glb"),
        "{e}"
    );
    let e = r.retarget_frame_into(&src, &mut out[..vo - 1]).unwrap_err();
    assert!(
        matches!(e, Error::VertexCount { got, expected, .. } if got == vo - 1 && expected == vo),
        "{e:?}"
    );
    assert!(e.to_string().contains("the output frame"), "{e}");
    // Two frames' worth of positions of half a frame each.
    let e = r.retarget_batch(&src, 2).unwrap_err();
    assert!(
        matches!(
            e,
            Error::VertexCount {
                got: 162,
                expected: 324,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("each of the 2 source frames"), "{e}");
    // Not whole frames at all.
    let e = r.retarget_batch(&src[..5], 2).unwrap_err();
    assert!(matches!(e, Error::Invalid { .. }), "{e:?}");
    assert!(e.to_string().contains("2 frames of 324"), "{e}");
    let e = r.retarget_batch(&src, usize::MAX).unwrap_err();
    assert!(matches!(e, Error::Invalid { .. }));

    let mut bad = src.clone();
    bad[7][1] = f32::NAN;
    let e = r.retarget_frame_into(&bad, &mut out).unwrap_err();
    assert!(e.to_string().contains("vertex 7 of frame 0"), "{e}");

    // Still usable after the errors.
    r.retarget_frame_into(&src, &mut out).unwrap();
    assert!(out.iter().flatten().all(|c| c.is_finite()));
}

#[test]
fn bad_options_are_errors() {
    let b = Bundle::load(&fixture()).unwrap();
    let e = Retargeter::from_bundle(
        b.clone(),
        RetargetOptions {
            threads: 0,
            ..RetargetOptions::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("threads"), "{e}");
    if !Backend::Tract.is_available() {
        let e = Retargeter::from_bundle(
            b,
            RetargetOptions {
                backend: Backend::Tract,
                ..RetargetOptions::default()
            },
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                Error::BackendUnavailable {
                    backend: Backend::Tract,
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(e.is_backend_unavailable());
        assert!(e.to_string().contains("--features tract"), "{e}");
    }
    let unknown = "onnx".parse::<Backend>().unwrap_err();
    assert_eq!(unknown.name, "onnx");
    let e = Error::from(unknown);
    assert!(
        matches!(&e, Error::UnknownBackend(u) if u.name == "onnx"),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        "backend: unknown backend 'onnx' (expected 'auto', 'ort', 'native' or 'tract')"
    );
    assert_eq!("TRACT".parse::<Backend>().unwrap(), Backend::Tract);
}
