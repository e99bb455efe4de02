//! Crafted and damaged models are errors for the native backend, never panics (issue 11):
//! shapes too large for memory, data that does not fill its dimensions, indices out of
//! range, operators it does not run, truncated and bit-flipped files. The models are built
//! here with a small protobuf writer, so each test shows exactly what the file holds.

use std::path::{Path, PathBuf};

use faceret::runtime::native::check_model_bytes;
use faceret::{Backend, Error, RetargetOptions, Retargeter};

// --------------------------------------------------------------------------- protobuf writer

fn varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, (u64::from(field) << 3) | u64::from(wire));
}

fn bytes_field(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    key(out, field, 2);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

fn int_field(out: &mut Vec<u8>, field: u32, v: i64) {
    key(out, field, 0);
    varint(out, v as u64);
}

fn packed_ints(out: &mut Vec<u8>, field: u32, vs: &[i64]) {
    let mut p = Vec::new();
    for &v in vs {
        varint(&mut p, v as u64);
    }
    bytes_field(out, field, &p);
}

/// A TensorProto: dims, element type (1 float, 7 int64), and stored values.
enum Stored<'a> {
    Floats(&'a [f32]),
    Ints(&'a [i64]),
    Raw(&'a [u8]),
    Nothing,
}

fn tensor(name: &str, dims: &[i64], dtype: i64, data: Stored<'_>) -> Vec<u8> {
    let mut t = Vec::new();
    packed_ints(&mut t, 1, dims);
    int_field(&mut t, 2, dtype);
    match data {
        Stored::Floats(v) => {
            let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            bytes_field(&mut t, 4, &b);
        }
        Stored::Ints(v) => packed_ints(&mut t, 7, v),
        Stored::Raw(b) => bytes_field(&mut t, 9, b),
        Stored::Nothing => {}
    }
    bytes_field(&mut t, 8, name.as_bytes());
    t
}

enum AttrValue<'a> {
    Int(i64),
    Ints(&'a [i64]),
    Tensor(Vec<u8>),
    Str(&'a str),
}

fn attribute(name: &str, v: AttrValue<'_>) -> Vec<u8> {
    let mut a = Vec::new();
    bytes_field(&mut a, 1, name.as_bytes());
    match v {
        AttrValue::Int(i) => {
            int_field(&mut a, 3, i);
            int_field(&mut a, 20, 2);
        }
        AttrValue::Ints(v) => {
            packed_ints(&mut a, 8, v);
            int_field(&mut a, 20, 7);
        }
        AttrValue::Tensor(t) => {
            bytes_field(&mut a, 5, &t);
            int_field(&mut a, 20, 4);
        }
        AttrValue::Str(s) => {
            bytes_field(&mut a, 4, s.as_bytes());
            int_field(&mut a, 20, 3);
        }
    }
    a
}

fn node(op: &str, name: &str, ins: &[&str], outs: &[&str], attrs: Vec<Vec<u8>>) -> Vec<u8> {
    node_in_domain(op, "", name, ins, outs, attrs)
}

fn node_in_domain(
    op: &str,
    domain: &str,
    name: &str,
    ins: &[&str],
    outs: &[&str],
    attrs: Vec<Vec<u8>>,
) -> Vec<u8> {
    let mut n = Vec::new();
    for i in ins {
        bytes_field(&mut n, 1, i.as_bytes());
    }
    for o in outs {
        bytes_field(&mut n, 2, o.as_bytes());
    }
    bytes_field(&mut n, 3, name.as_bytes());
    bytes_field(&mut n, 4, op.as_bytes());
    for a in attrs {
        bytes_field(&mut n, 5, &a);
    }
    if !domain.is_empty() {
        bytes_field(&mut n, 7, domain.as_bytes());
    }
    n
}

const INPUTS: [&str; 14] = [
    "a_vertices",
    "b_vertices",
    "a_mesh_nbr_idx",
    "a_mesh_nbr_w",
    "a_assign",
    "a_pool_w",
    "a_pooled_nbr_idx",
    "a_pooled_nbr_w",
    "b_mesh_nbr_idx",
    "b_mesh_nbr_w",
    "b_assign",
    "b_pool_w",
    "b_pooled_nbr_idx",
    "b_pooled_nbr_w",
];

/// A model with the bundle interface whose A→B output depends on the f32 tensor `crafted`
/// computed by `nodes` (summed, times zero, added to the frame), B→A the identity.
fn bundle_model(mut nodes: Vec<Vec<u8>>, initializers: Vec<Vec<u8>>) -> Vec<u8> {
    nodes.push(node(
        "ReduceSum",
        "sum",
        &["crafted"],
        &["s"],
        vec![attribute("keepdims", AttrValue::Int(0))],
    ));
    nodes.push(node("Mul", "zero", &["s", "z"], &["s0"], vec![]));
    nodes.push(node(
        "Add",
        "out",
        &["a_vertices", "s0"],
        &["b_from_a"],
        vec![],
    ));
    nodes.push(node(
        "Identity",
        "back",
        &["b_vertices"],
        &["a_from_b"],
        vec![],
    ));
    let mut inits = initializers;
    inits.push(tensor("z", &[], 1, Stored::Floats(&[0.0])));
    let mut g = Vec::new();
    for n in &nodes {
        bytes_field(&mut g, 1, n);
    }
    bytes_field(&mut g, 2, b"crafted");
    for t in &inits {
        bytes_field(&mut g, 5, t);
    }
    for name in INPUTS {
        let mut vi = Vec::new();
        bytes_field(&mut vi, 1, name.as_bytes());
        bytes_field(&mut g, 11, &vi);
    }
    for name in ["b_from_a", "a_from_b"] {
        let mut vi = Vec::new();
        bytes_field(&mut vi, 1, name.as_bytes());
        bytes_field(&mut g, 12, &vi);
    }
    let mut m = Vec::new();
    int_field(&mut m, 1, 8);
    let mut opset = Vec::new();
    int_field(&mut opset, 2, 18);
    bytes_field(&mut m, 8, &opset);
    bytes_field(&mut m, 7, &g);
    m
}

/// check_model_bytes' error message (the test fails if the model is accepted).
fn refused(model: &[u8]) -> String {
    refusal(model).to_string()
}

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

#[test]
fn stored_data_must_fill_the_dimensions() {
    let gather = || vec![node("Gather", "g", &["W", "I"], &["crafted"], vec![])];
    let idx = || tensor("I", &[1], 7, Stored::Ints(&[0]));
    let e = refused(&bundle_model(
        gather(),
        vec![tensor("W", &[3, 4], 1, Stored::Floats(&[1.0; 5])), idx()],
    ));
    assert!(
        e.contains("tensor 'W'") && e.contains("5 values stored for dimensions [3, 4]"),
        "{e}"
    );
    // raw data: 7 bytes is not a whole number of floats, 8 bytes not 12 floats
    for raw in [&[0u8; 7][..], &[0u8; 8][..]] {
        let e = refused(&bundle_model(
            gather(),
            vec![tensor("W", &[3, 4], 1, Stored::Raw(raw)), idx()],
        ));
        assert!(
            e.contains("tensor 'W'") && e.contains("stored for dimensions [3, 4]"),
            "{e}"
        );
    }
    // a negative dimension
    let e = refused(&bundle_model(
        gather(),
        vec![tensor("W", &[-1, 4], 1, Stored::Nothing), idx()],
    ));
    assert!(e.contains("dimension -1"), "{e}");
}

#[test]
fn gather_indices_out_of_range_are_errors() {
    for (idx, shown) in [
        (3i64, "index 3"),
        (-4, "index -4"),
        (i64::MIN, "index -9223372036854775808"),
    ] {
        let e = refused(&bundle_model(
            vec![node("Gather", "g", &["W", "I"], &["crafted"], vec![])],
            vec![
                tensor("W", &[3, 2], 1, Stored::Floats(&[0.0; 6])),
                tensor("I", &[2], 7, Stored::Ints(&[0, idx])),
            ],
        ));
        assert!(
            e.contains("Gather node 'g'") && e.contains(shown) && e.contains("out of range for 3"),
            "{e}"
        );
    }
}

/// The graph-convolution form the backend fuses into a sparse product, with a neighbour
/// index past the vertices: refused, on the frame data (fused path) and on constants.
#[test]
fn a_convolution_with_a_bad_neighbour_index_is_an_error() {
    let conv = |data: &str| {
        vec![
            node(
                "Gather",
                "nbr",
                &[data, "idx"],
                &["g"],
                vec![attribute("axis", AttrValue::Int(1))],
            ),
            node("Mul", "w", &["g", "wt"], &["gw"], vec![]),
            node(
                "ReduceSum",
                "conv",
                &["gw", "ax"],
                &["crafted"],
                vec![attribute("keepdims", AttrValue::Int(0))],
            ),
        ]
    };
    let inits = |bad: i64| {
        vec![
            tensor(
                "idx",
                &[16, 2],
                7,
                Stored::Ints(&[[0, 1], [1, bad]].repeat(8).concat()),
            ),
            tensor("wt", &[16, 2, 1], 1, Stored::Floats(&[0.5; 32])),
            tensor("ax", &[1], 7, Stored::Ints(&[2])),
        ]
    };
    // sane indices run (fused: the data is the frame)
    check_model_bytes(&bundle_model(conv("a_vertices"), inits(2))).unwrap();
    for bad in [16, -17, 1 << 40] {
        let e = refused(&bundle_model(conv("a_vertices"), inits(bad)));
        assert!(
            e.contains("Gather node 'nbr'") && e.contains("out of range for 16"),
            "{e}"
        );
    }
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
    let e = refused(&bundle_model(
        vec![node_in_domain(
            "FusedMatMul",
            "com.microsoft",
            "f",
            &["a_vertices", "a_vertices"],
            &["crafted"],
            vec![],
        )],
        vec![],
    ));
    assert!(e.contains("com.microsoft:FusedMatMul"), "{e}");
    // a supported operator with the wrong number of inputs
    let e = refused(&bundle_model(
        vec![node("Add", "add1", &["a_vertices"], &["crafted"], vec![])],
        vec![],
    ));
    assert!(
        e.contains("Add node 'add1'") && e.contains("1 inputs, Add takes 2"),
        "{e}"
    );
    // an attribute of the wrong kind
    let e = refused(&bundle_model(
        vec![node(
            "Gather",
            "g",
            &["a_vertices", "I"],
            &["crafted"],
            vec![attribute("axis", AttrValue::Str("one"))],
        )],
        vec![tensor("I", &[1], 7, Stored::Ints(&[0]))],
    ));
    assert!(e.contains("attribute 'axis' should be an int"), "{e}");
}

#[test]
fn shapes_too_large_for_memory_are_errors() {
    let shape =
        |name: &str, dims: &[i64]| tensor(name, &[dims.len() as i64], 7, Stored::Ints(dims));
    // Reshape, Expand and ConstantOfShape asked for 2^80 and 2^40 values
    let e = refused(&bundle_model(
        vec![node(
            "Reshape",
            "r",
            &["a_vertices", "s"],
            &["crafted"],
            vec![],
        )],
        vec![shape("s", &[1 << 40, 1 << 40])],
    ));
    assert!(e.contains("Reshape node 'r'"), "{e}");
    let e = refused(&bundle_model(
        vec![node(
            "Expand",
            "x",
            &["a_vertices", "s"],
            &["crafted"],
            vec![],
        )],
        vec![shape("s", &[1 << 20, 1 << 20, 16, 3])],
    ));
    assert!(
        e.contains("Expand node 'x'") && e.contains("holds more than"),
        "{e}"
    );
    let e = refused(&bundle_model(
        vec![node("ConstantOfShape", "c", &["s"], &["crafted"], vec![])],
        vec![shape("s", &[1 << 30, 1 << 10])],
    ));
    assert!(
        e.contains("ConstantOfShape node 'c'") && e.contains("holds more than"),
        "{e}"
    );
    // Range with 2^62 steps
    let e = refused(&bundle_model(
        vec![
            node("Range", "rg", &["lo", "hi", "d"], &["ri"], vec![]),
            node(
                "Cast",
                "f",
                &["ri"],
                &["crafted"],
                vec![attribute("to", AttrValue::Int(1))],
            ),
        ],
        vec![
            tensor("lo", &[], 7, Stored::Ints(&[0])),
            tensor("hi", &[], 7, Stored::Ints(&[1 << 62])),
            tensor("d", &[], 7, Stored::Ints(&[1])),
        ],
    ));
    assert!(
        e.contains("Range node 'rg'") && e.contains("holds more than"),
        "{e}"
    );
}

#[test]
fn malformed_operands_are_errors() {
    let w = || tensor("W", &[2, 3], 1, Stored::Floats(&[1.0; 6]));
    // (nodes, initializers, the error wanted)
    type Case<'a> = (Vec<Vec<u8>>, Vec<Vec<u8>>, &'a str);
    let cases: Vec<Case<'_>> = vec![
        (
            vec![node(
                "Transpose",
                "t",
                &["W"],
                &["crafted"],
                vec![attribute("perm", AttrValue::Ints(&[0, 0]))],
            )],
            vec![w()],
            "not a permutation",
        ),
        (
            vec![node(
                "Transpose",
                "t",
                &["W"],
                &["crafted"],
                vec![attribute("perm", AttrValue::Ints(&[2, 0, 1]))],
            )],
            vec![w()],
            "perm",
        ),
        (
            vec![node(
                "Concat",
                "c",
                &["W", "a_vertices"],
                &["crafted"],
                vec![attribute("axis", AttrValue::Int(0))],
            )],
            vec![w()],
            "Concat of",
        ),
        (
            vec![node("MatMul", "m", &["W", "W"], &["crafted"], vec![])],
            vec![w()],
            "MatMul: [2, 3] × [2, 3]",
        ),
        (
            vec![node(
                "Gemm",
                "g",
                &["W", "W", "W"],
                &["crafted"],
                vec![attribute("transB", AttrValue::Int(1))],
            )],
            vec![w()],
            "Gemm: C [2, 3] for a 2×2 product",
        ),
        (
            vec![node(
                "Einsum",
                "e",
                &["W", "W"],
                &["crafted"],
                vec![attribute("equation", AttrValue::Str("ij,jk->ik"))],
            )],
            vec![w()],
            "letter 'j' has sizes 3 and 2",
        ),
        (
            vec![node(
                "Einsum",
                "e",
                &["W", "W"],
                &["crafted"],
                vec![attribute("equation", AttrValue::Str("ii,ij->j"))],
            )],
            vec![w()],
            "twice in one term",
        ),
        (
            vec![node("Squeeze", "s", &["W", "ax"], &["crafted"], vec![])],
            vec![w(), tensor("ax", &[1], 7, Stored::Ints(&[1]))],
            "Squeeze: axis 1 of [2, 3] is not 1",
        ),
        (
            vec![node("Unsqueeze", "u", &["W", "ax"], &["crafted"], vec![])],
            vec![w(), tensor("ax", &[9], 7, Stored::Ints(&[0; 9]))],
            "9 values",
        ),
        (
            vec![
                node("Transpose", "t", &["W"], &["wt"], vec![]),
                node("Add", "a", &["wt", "a_vertices"], &["crafted"], vec![]),
            ],
            vec![w()],
            "do not broadcast",
        ),
        (
            vec![node(
                "BatchNormalization",
                "bn",
                &["W", "p", "p", "p", "p"],
                &["crafted"],
                vec![],
            )],
            vec![w(), tensor("p", &[2], 1, Stored::Floats(&[1.0; 2]))],
            "parameters of 2, 2, 2, 2 values for 3 channels",
        ),
        (
            vec![node(
                "ConstantOfShape",
                "c",
                &["s"],
                &["crafted"],
                vec![attribute(
                    "value",
                    AttrValue::Tensor(tensor("v", &[2], 1, Stored::Floats(&[1.0, 2.0]))),
                )],
            )],
            vec![tensor("s", &[1], 7, Stored::Ints(&[4]))],
            "holds 2 values, expected one",
        ),
    ];
    for (nodes, inits, want) in cases {
        let e = refused(&bundle_model(nodes, inits));
        assert!(e.contains(want), "wanted '{want}' in: {e}");
    }
}

#[test]
fn slice_bounds_at_the_integer_limits_are_clamped() {
    let ints = |name: &str, v: &[i64]| tensor(name, &[v.len() as i64], 7, Stored::Ints(v));
    for (starts, ends, steps) in [
        ([i64::MIN], [i64::MAX], [i64::MAX]),
        ([i64::MAX], [i64::MIN], [i64::MIN]),
        ([0], [i64::MAX], [1]),
        ([-1], [i64::MIN], [-1]),
    ] {
        // a Slice of the frame ([1, 16, 3]) along axis 1: runs, whatever it selects
        check_model_bytes(&bundle_model(
            vec![node(
                "Slice",
                "sl",
                &["a_vertices", "st", "en", "ax", "sp"],
                &["crafted"],
                vec![],
            )],
            vec![
                ints("st", &starts),
                ints("en", &ends),
                ints("ax", &[1]),
                ints("sp", &steps),
            ],
        ))
        .unwrap();
    }
    let e = refused(&bundle_model(
        vec![node(
            "Slice",
            "sl",
            &["a_vertices", "st", "en", "ax", "sp"],
            &["crafted"],
            vec![],
        )],
        vec![
            ints("st", &[0]),
            ints("en", &[1]),
            ints("ax", &[1]),
            ints("sp", &[0]),
        ],
    ));
    assert!(e.contains("step 0"), "{e}");
}

#[test]
fn malformed_protobuf_is_an_error() {
    let m = bundle_model(
        vec![node("Identity", "i", &["a_vertices"], &["crafted"], vec![])],
        vec![],
    );
    check_model_bytes(&m).unwrap();
    // every truncation
    for n in 0..m.len() {
        assert!(
            check_model_bytes(&m[..n]).is_err(),
            "prefix of {n} bytes accepted"
        );
    }
    // a group (wire type 3), a varint of eleven bytes, a length past the end
    for bad in [
        &[0x0bu8][..],
        &[
            0x08, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01,
        ],
        &[0x3a, 0xff, 0xff, 0xff, 0xff, 0x0f],
    ] {
        let e = refused(bad);
        assert!(e.contains("protobuf"), "{e}");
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
