//! Without ONNX Runtime on the machine the viewer's engine still runs a bundle: its default
//! backend (`auto`) is the native one for every graph the native backend runs. Its own test
//! binary, because ONNX Runtime is loaded (or not) once per process.

use std::path::Path;

use faceret::bundle::Bundle;
use faceret_viewer::engine::EngineTarget;

#[test]
fn without_onnx_runtime_the_engine_runs_natively() {
    // The only test of this process: nothing has looked for the library yet.
    std::env::set_var("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so");
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny");
    let bundle = Bundle::load(&dir).unwrap();
    let source = bundle.a.rest.positions.clone();
    let mut engine = EngineTarget::open(bundle).unwrap();
    let said = engine.describe();
    assert!(said.starts_with("native backend"), "{said}");
    let mut out = Vec::new();
    engine.frame(0, &source, &mut out).unwrap();
    assert_eq!(out.len(), engine.target_vertex_count());
    assert!(out.iter().flatten().all(|c| c.is_finite()));
}
