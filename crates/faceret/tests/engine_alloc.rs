//! `Retargeter::retarget_frame_into` allocates nothing per frame (ort and native backends): a counting global
//! allocator sees zero allocations over 200 frames after the first. (ONNX Runtime's own C++
//! allocations go through its arena, not through Rust's allocator; they are not counted here.)

use std::path::Path;

use faceret::{Backend, RetargetOptions, Retargeter};

#[path = "../examples/support/counting_alloc.rs"]
mod counting_alloc;

#[test]
fn per_frame_calls_do_not_allocate() {
    // One test (the counter is global): both backends that promise it.
    for backend in [Backend::Ort, Backend::Native] {
        check(backend);
    }
}

fn check(backend: Backend) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny");
    let options = RetargetOptions {
        backend,
        ..RetargetOptions::default()
    };
    let mut r = Retargeter::load(dir, options).unwrap();
    let rest = r.source().rest.positions.clone();
    let jaw = r.source().rest.morph_targets[0].deltas.clone();
    let mut frames: Vec<Vec<[f32; 3]>> = Vec::new();
    for i in 0..200 {
        let w = (i as f32 * 0.1).sin().abs();
        frames.push(
            rest.iter()
                .zip(&jaw)
                .map(|(p, d)| [p[0] + w * d[0], p[1] + w * d[1], p[2] + w * d[2]])
                .collect(),
        );
    }
    let mut out = vec![[0.0f32; 3]; r.target_vertex_count()];
    r.retarget_frame_into(&frames[0], &mut out).unwrap(); // warm-up
    let first = out.clone();

    counting_alloc::start();
    let mut moved = 0.0f32;
    for f in &frames[1..] {
        r.retarget_frame_into(f, &mut out).unwrap();
        moved = moved.max((out[0][1] - first[0][1]).abs());
    }
    let n = counting_alloc::stop();
    println!("{backend}: {n} Rust allocations in 199 frames; largest change of vertex 0: {moved}");
    assert_eq!(n, 0, "{backend}: retarget_frame_into allocated");
    assert!(moved > 0.0, "the output did not follow the input");
}
