//! Every operator of the native backend against onnxruntime: tests/vectors/native_ops.json
//! (written by tests/native_ops_vectors.py) holds one-operator models, their inputs and the
//! outputs onnxruntime computed. Each model runs here twice, with every input a constant
//! (the operators run while compiling, as table arithmetic does) and with its data inputs
//! dynamic (the dry run on zeros, then a run: the per-frame path, fusions included), and
//! must match. Operators the backend does not run must be refused by name.

use std::collections::BTreeSet;
use std::path::Path;

use faceret_native::{evaluate, operators, Data, Tensor};
use serde_json::Value;

/// onnxruntime and the native backend sum in different orders (and the backend's exp is
/// within 2 ulp): agreement to this, relative to the value's size, and absolute near zero.
const TOLERANCE: f32 = 1e-5;

fn vectors() -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/vectors/native_ops.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (run python tests/native_ops_vectors.py)",
            path.display()
        )
    });
    serde_json::from_str(&text).unwrap()
}

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn tensor(v: &Value) -> Tensor {
    let shape: Vec<usize> = serde_json::from_value(v["shape"].clone()).unwrap();
    let data = &v["data"];
    match v["dtype"].as_str().unwrap() {
        "f32" => Tensor::f32(shape, serde_json::from_value(data.clone()).unwrap()),
        "i64" => Tensor::i64(shape, serde_json::from_value(data.clone()).unwrap()),
        "bool" => Tensor::bool(shape, serde_json::from_value(data.clone()).unwrap()),
        other => panic!("dtype {other}"),
    }
    .unwrap()
}

/// Why `got` differs from `want`, if it does.
fn difference(got: &Tensor, want: &Tensor) -> Option<String> {
    if got.shape() != want.shape() {
        return Some(format!(
            "shape {:?}, expected {:?}",
            got.shape(),
            want.shape()
        ));
    }
    match (got.data(), want.data()) {
        (Data::F32(g), Data::F32(w)) => {
            let worst = g
                .iter()
                .zip(w)
                .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
                .fold(0.0f32, f32::max);
            (worst > TOLERANCE).then(|| format!("differs by {worst:e}: {g:?} vs {w:?}"))
        }
        (Data::I64(g), Data::I64(w)) => (g != w).then(|| format!("{g:?} vs {w:?}")),
        (Data::Bool(g), Data::Bool(w)) => (g != w).then(|| format!("{g:?} vs {w:?}")),
        _ => Some(format!(
            "type {:?}, expected {:?}",
            got.dtype(),
            want.dtype()
        )),
    }
}

#[test]
fn every_operator_matches_onnxruntime() {
    let v = vectors();
    let cases = v["cases"].as_array().unwrap();
    let mut failures = Vec::new();
    let mut tested = BTreeSet::new();
    for case in cases {
        let name = case["name"].as_str().unwrap();
        tested.insert(case["op"].as_str().unwrap().to_string());
        let model = hex(case["model"].as_str().unwrap());
        let inputs: Vec<(String, Tensor, bool)> = case["inputs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| {
                let n = i["name"].as_str().unwrap().to_string();
                (n, tensor(i), i["dynamic"].as_bool().unwrap())
            })
            .collect();
        let want: Vec<(String, Tensor)> = case["outputs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|o| (o["name"].as_str().unwrap().to_string(), tensor(o)))
            .collect();
        let all_const: Vec<(String, Tensor)> = inputs
            .iter()
            .map(|(n, t, _)| (n.clone(), t.clone()))
            .collect();
        let (dynamic, consts): (Vec<_>, Vec<_>) = inputs.iter().partition(|(_, _, d)| *d);
        let strip = |v: Vec<&(String, Tensor, bool)>| -> Vec<(String, Tensor)> {
            v.into_iter()
                .map(|(n, t, _)| (n.clone(), t.clone()))
                .collect()
        };
        for (path, result) in [
            ("folded", evaluate(&model, all_const, Vec::new())),
            ("per-frame", evaluate(&model, strip(consts), strip(dynamic))),
        ] {
            match result {
                Err(e) => failures.push(format!("{name} ({path}): {e}")),
                Ok(got) => {
                    for ((gn, g), (wn, w)) in got.iter().zip(&want) {
                        assert_eq!(gn, wn);
                        if let Some(d) = difference(g, w) {
                            failures.push(format!("{name} ({path}) {gn}: {d}"));
                        }
                    }
                    if got.len() != want.len() {
                        failures.push(format!("{name} ({path}): {} outputs", got.len()));
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let supported: BTreeSet<String> = operators().map(String::from).collect();
    let untested: Vec<_> = supported.difference(&tested).collect();
    assert!(
        untested.is_empty(),
        "operators without a vector: {untested:?}"
    );
    let unknown: Vec<_> = tested.difference(&supported).collect();
    assert!(
        unknown.is_empty(),
        "vectors of operators it does not run: {unknown:?}"
    );
    println!(
        "{} cases, {} operators, each folded and per frame, match onnxruntime {}",
        cases.len(),
        tested.len(),
        v["onnxruntime"]
    );
}

#[test]
fn operators_it_does_not_run_are_refused_by_name() {
    let v = vectors();
    for case in v["refused"].as_array().unwrap() {
        let model = hex(case["model"].as_str().unwrap());
        let x = Tensor::f32(vec![2, 3], vec![0.5; 6]).unwrap();
        let e = match evaluate(&model, Vec::new(), vec![("x".into(), x)]) {
            Ok(_) => panic!("{}: accepted", case["name"]),
            Err(e) => e.to_string(),
        };
        let want = case["error"].as_str().unwrap();
        assert!(
            e.contains(want),
            "{}: wanted '{want}' in '{e}'",
            case["name"]
        );
    }
}
