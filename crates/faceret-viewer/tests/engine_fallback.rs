//! When ONNX Runtime cannot run on this machine the viewer's engine runs the bundle on the
//! native backend and says why, instead of showing no target: it acts on the error's kind
//! (`faceret::Error::is_backend_unavailable`), not on its text. Its own test binary, because
//! ONNX Runtime is loaded (or not) once per process.

use std::path::Path;

use faceret::bundle::Bundle;
use faceret_viewer::engine::EngineTarget;

#[test]
fn without_onnx_runtime_the_engine_runs_natively_and_says_why() {
    // The only test of this process: nothing has looked for the library yet.
    std::env::set_var("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so");
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny");
    let bundle = Bundle::load(&dir).unwrap();
    let source = bundle.a.rest.positions.clone();
    let mut engine = EngineTarget::open(bundle).unwrap();
    assert!(
        matches!(engine.fallback, Some(faceret::Error::OrtDylibPath { .. })),
        "{:?}",
        engine.fallback
    );
    let said = engine.describe();
    assert!(
        said.starts_with("native backend") && said.contains("ORT_DYLIB_PATH"),
        "{said}"
    );
    let mut out = Vec::new();
    engine.frame(0, &source, &mut out).unwrap();
    assert_eq!(out.len(), engine.target_vertex_count());
    assert!(out.iter().flatten().all(|c| c.is_finite()));
}
