//! Crafted and damaged models are errors for the executor, never panics (issue 11): shapes
//! too large for memory, data that does not fill its dimensions, indices out of range,
//! operators it does not run, truncated files. The models are built with a small protobuf
//! writer (`support/onnx_writer.rs`), so each test shows exactly what the file holds; each
//! runs as a bundle graph runs, its frame inputs dynamic ([`run`]). The same models through a
//! bundle, and the errors `faceret` makes of these, are `crates/faceret/tests/native_backend.rs`.

mod support;

use faceret_native::{evaluate, NativeError, NativeResult, Tensor};
use support::onnx_writer::{
    attribute, bundle_model, node, node_in_domain, tensor, AttrValue, Stored,
};

/// Runs `model` with both characters' frames dynamic (one frame of 16 vertices each) and its
/// other inputs unfed, as the per-frame path runs a bundle graph.
fn run(model: &[u8]) -> NativeResult<Vec<(String, Tensor)>> {
    let frame = || Tensor::f32(vec![1, 16, 3], vec![0.25; 48]).unwrap();
    evaluate(
        model,
        Vec::new(),
        vec![
            ("a_vertices".into(), frame()),
            ("b_vertices".into(), frame()),
        ],
    )
}

/// The executor's error (the test fails if the model is accepted).
fn refusal(model: &[u8]) -> NativeError {
    match run(model) {
        Ok(outputs) => panic!("accepted: {} outputs", outputs.len()),
        Err(e) => e,
    }
}

/// The executor's error message (the test fails if the model is accepted).
fn refused(model: &[u8]) -> String {
    refusal(model).to_string()
}

#[test]
fn the_builder_makes_models_the_executor_runs() {
    // The harness itself: an honest crafted model runs, and the frame passes through.
    let m = bundle_model(
        vec![node("Gather", "g", &["W", "I"], &["crafted"], vec![])],
        vec![
            tensor("W", &[3, 2], 1, Stored::Floats(&[1., 2., 3., 4., 5., 6.])),
            tensor("I", &[2], 7, Stored::Ints(&[2, -1])),
        ],
    );
    let outputs = run(&m).unwrap();
    let names: Vec<&str> = outputs.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["b_from_a", "a_from_b"]);
    assert_eq!(outputs[0].1.shape(), [1, 16, 3]);
    assert_eq!(outputs[0].1.as_f32().unwrap(), &[0.25; 48][..]);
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
    run(&bundle_model(conv("a_vertices"), inits(2))).unwrap();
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
    match error.root() {
        NativeError::UnsupportedOperator { operator } => assert_eq!(operator, "Tanh"),
        other => panic!("not an unsupported operator: {other:?}"),
    }
    assert_eq!(error.node(), Some("Tanh node 'squash'"));
    assert!(error.is_unsupported());
    let e = error.to_string();
    assert!(
        e.contains("Tanh node 'squash'") && e.contains("operator Tanh is not supported"),
        "{e}"
    );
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
    let error = refusal(&bundle_model(
        vec![node(
            "Gather",
            "g",
            &["a_vertices", "I"],
            &["crafted"],
            vec![attribute("axis", AttrValue::Str("one"))],
        )],
        vec![tensor("I", &[1], 7, Stored::Ints(&[0]))],
    ));
    assert!(
        matches!(error.root(), NativeError::Attribute(_)),
        "{error:?}"
    );
    assert!(!error.is_unsupported());
    let e = error.to_string();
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
        run(&bundle_model(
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
    run(&m).unwrap();
    // every truncation
    for n in 0..m.len() {
        assert!(run(&m[..n]).is_err(), "prefix of {n} bytes accepted");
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
