//! The native backend as a bundle meets it (issue 11): crafted and damaged models through
//! `check_model_bytes` and `Retargeter::load`, and the executor's errors as the crate's, naming
//! the model file and keeping their kind (a model it does not run is `UnsupportedModel`, which
//! the default backend takes to ONNX Runtime). What the executor itself refuses, case by case,
//! is `crates/faceret-native/tests/hardening.rs`, whose protobuf writer this file shares.

#[path = "../../faceret-native/tests/support/onnx_writer.rs"]
mod onnx_writer;

use std::path::{Path, PathBuf};

use faceret::runtime::native::check_model_bytes;
use faceret::{Backend, Error, RetargetOptions, Retargeter};
use onnx_writer::{attribute, bundle_model, node, tensor, AttrValue, Stored};

/// check_model_bytes' error (the test fails if the model is accepted): the kinds a bundle
/// with this model gives, said of the checked model.
fn refusal(model: &[u8]) -> Error {
    match check_model_bytes(model) {
        Ok(c) => panic!("accepted: {c:?}"),
        Err(
            e @ (Error::Format { .. } | Error::UnsupportedModel { .. } | Error::Runtime { .. }),
        ) => {
            assert!(
                e.to_string()
                    .starts_with(faceret::runtime::native::CHECKED_MODEL),
                "{e}"
            );
            e
        }
        Err(e) => panic!("not a model error: {e:?}"),
    }
}

/// A copy of the fixture bundle whose model a test replaces with a crafted one: without the
/// manifest's checksums, which would refuse the crafted model before the backend sees it.
fn fixture_copy_to_craft() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for f in std::fs::read_dir(fixture()).unwrap() {
        let p = f.unwrap().path();
        std::fs::copy(&p, dir.path().join(p.file_name().unwrap())).unwrap();
    }
    let manifest = dir.path().join("faceret.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    m.as_object_mut().unwrap().remove("checksums");
    std::fs::write(&manifest, m.to_string()).unwrap();
    dir
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny")
}

// --------------------------------------------------------------------------- the tests

#[test]
fn the_builder_makes_models_the_backend_accepts() {
    // The harness itself: an honest crafted model runs.
    let m = bundle_model(
        vec![node("Gather", "g", &["W", "I"], &["crafted"], vec![])],
        vec![
            tensor("W", &[3, 2], 1, Stored::Floats(&[1., 2., 3., 4., 5., 6.])),
            tensor("I", &[2], 7, Stored::Ints(&[2, -1])),
        ],
    );
    let c = check_model_bytes(&m).unwrap();
    assert_eq!(c.vertices, [16, 16]);
    assert_eq!(
        c.operators,
        ["Add", "Gather", "Identity", "Mul", "ReduceSum"]
    );
}

/// Issue 11's reproduction: `initializer dims [2^61, 8]` without data made the product of
/// the dimensions wrap to 0 (= the 0 values stored), and the Gather on it sliced out of
/// range: `faceret run --backend native` exited with a panic (101).
#[test]
fn a_huge_initializer_without_data_is_an_error_in_the_bundle_loader() {
    let dir = fixture_copy_to_craft();
    let m = bundle_model(
        vec![node(
            "Gather",
            "gather_huge",
            &["W", "I"],
            &["crafted"],
            vec![attribute("axis", AttrValue::Int(0))],
        )],
        vec![
            tensor("W", &[1 << 61, 8], 1, Stored::Nothing),
            tensor("I", &[1], 7, Stored::Ints(&[0])),
        ],
    );
    std::fs::write(dir.path().join("model.onnx"), &m).unwrap();
    let options = RetargetOptions {
        backend: Backend::Native,
        ..RetargetOptions::default()
    };
    let e = match Retargeter::load(dir.path(), options) {
        Ok(_) => panic!("loaded"),
        Err(e) => e,
    };
    let text = e.to_string();
    assert!(matches!(e, Error::Format { .. }), "{e:?}");
    assert!(
        text.contains("model.onnx")
            && text.contains("tensor 'W'")
            && text.contains("[2305843009213693952, 8]")
            && text.contains("holds more than"),
        "{text}"
    );
}

/// Each stage's failure keeps its kind: what cannot be read or compiled is a format error of
/// the model, said with what the backend was doing.
#[test]
fn the_executors_errors_say_what_the_backend_was_doing() {
    let e = refusal(&[0x0b]);
    assert!(matches!(e, Error::Format { .. }), "{e:?}");
    let text = e.to_string();
    assert!(
        text.contains("the native backend cannot read this model: ") && text.contains("protobuf"),
        "{text}"
    );
    let e = refusal(&bundle_model(
        vec![node("Gather", "g", &["W", "I"], &["crafted"], vec![])],
        vec![
            tensor("W", &[3, 2], 1, Stored::Floats(&[0.0; 6])),
            tensor("I", &[1], 7, Stored::Ints(&[3])),
        ],
    ));
    assert!(matches!(e, Error::Format { .. }), "{e:?}");
    let text = e.to_string();
    assert!(
        text.contains("the native backend cannot run this model: Gather node 'g': "),
        "{text}"
    );
}

#[test]
fn operators_it_does_not_run_are_named_with_their_node() {
    let tanh = bundle_model(
        vec![node(
            "Tanh",
            "squash",
            &["a_vertices"],
            &["crafted"],
            vec![],
        )],
        vec![],
    );
    let error = refusal(&tanh);
    match &error {
        Error::UnsupportedModel {
            backend: Backend::Native,
            operator: Some(op),
            node: Some(node),
            ..
        } => assert_eq!((op.as_str(), node.as_str()), ("Tanh", "Tanh node 'squash'")),
        other => panic!("not an unsupported operator: {other:?}"),
    }
    let e = error.to_string();
    assert!(
        e.contains("Tanh node 'squash'") && e.contains("operator Tanh is not supported"),
        "{e}"
    );
    // The same from a bundle: the model file is named, the kind kept.
    let dir = fixture_copy_to_craft();
    std::fs::write(dir.path().join("model.onnx"), &tanh).unwrap();
    let native = RetargetOptions {
        backend: Backend::Native,
        ..RetargetOptions::default()
    };
    match Retargeter::load(dir.path(), native) {
        Err(Error::UnsupportedModel {
            model, operator, ..
        }) => {
            assert_eq!(model, dir.path().join("model.onnx"));
            assert_eq!(operator.as_deref(), Some("Tanh"));
        }
        other => panic!("not an unsupported operator: {other:?}"),
    }
    // The default backend (auto) takes such a graph to ONNX Runtime instead; this one lacks
    // the bundle's output, so ONNX Runtime refuses it too (or cannot run here), and the error
    // says both.
    match Retargeter::load(dir.path(), RetargetOptions::default()) {
        Ok(r) => assert!(r.describe().contains("ort backend"), "{}", r.describe()),
        Err(e) => {
            let e = e.to_string();
            assert!(
                e.contains("the native backend does not run it") && e.contains("Tanh"),
                "{e}"
            );
        }
    }
}

#[test]
fn a_bundle_model_checks_with_its_own_tables() {
    let bundle = faceret::bundle::Bundle::load(&fixture()).unwrap();
    let model = std::fs::read(fixture().join("model.onnx")).unwrap();
    let a = faceret::bundle::TableFeeds::new(faceret::bundle::Side::A, &bundle.a.tables);
    let b = faceret::bundle::TableFeeds::new(faceret::bundle::Side::B, &bundle.b.tables);
    let c = faceret::runtime::native::check_model_bytes_with(&model, &a, &b).unwrap();
    assert_eq!(c.vertices, [324, 375]);
    assert!(c.operators.contains(&"Einsum"), "{c:?}");
    // the same tables with one neighbour index past the vertices: refused
    let mut bad = a.clone();
    bad.mesh_nbr_idx[5] = 324;
    let e = faceret::runtime::native::check_model_bytes_with(&model, &bad, &b).unwrap_err();
    assert!(e.to_string().contains("out of range for 324"), "{e}");
}

/// The fixture bundle's real model, damaged: every truncation at a stride, and bit flips
/// from a fixed seed. Each is accepted or refused; none panics (the fuzz target
/// `native_onnx` does the same at scale).
#[test]
fn damaged_copies_of_a_real_model_never_panic() {
    let model = std::fs::read(fixture().join("model.onnx")).unwrap();
    check_model_bytes(&model).unwrap();
    for n in (0..model.len()).step_by(97) {
        let _ = check_model_bytes(&model[..n]);
    }
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (mut accepted, mut refused) = (0, 0);
    for _ in 0..150 {
        let mut m = model.clone();
        for _ in 0..1 + next() % 4 {
            let at = (next() % m.len() as u64) as usize;
            m[at] ^= 1 << (next() % 8);
        }
        match check_model_bytes(&m) {
            Ok(_) => accepted += 1,
            Err(_) => refused += 1,
        }
    }
    println!("bit-flipped copies: {accepted} accepted, {refused} refused");
}
