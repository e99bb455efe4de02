//! The engine against onnxruntime-python: tests/fixtures/engine_tiny is an untrained test-fixture
//! bundle (tests/fixtures/make_engine_fixture.py) whose parity.bin holds input frames and the
//! outputs onnxruntime-python computed for them, with tables from faceret_train.core.tables. Both
//! directions, the batch and the per-frame paths, batch splitting, and the tract backend when
//! faceret is built with `--features tract`.
//!
//! The trained demo bundle (models/demo) is checked the same way by
//! python/tests/test_engine_parity.py, which runs onnxruntime-python itself.

use std::path::{Path, PathBuf};

use faceret::bundle::Bundle;
use faceret::{Backend, Direction, RetargetOptions, Retargeter};

const TOLERANCE: f32 = 1e-4;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny")
}

struct Parity {
    arrays: Vec<(String, Vec<usize>, Vec<[f32; 3]>)>,
}

impl Parity {
    fn load() -> Parity {
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(fixture().join("parity.json")).unwrap())
                .unwrap();
        let blob = std::fs::read(fixture().join("parity.bin")).unwrap();
        let mut at = 0;
        let mut arrays = Vec::new();
        for a in meta["arrays"].as_array().unwrap() {
            let shape: Vec<usize> = a["shape"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d.as_u64().unwrap() as usize)
                .collect();
            let n: usize = shape.iter().product();
            let floats: Vec<f32> = blob[at..at + 4 * n]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                .collect();
            at += 4 * n;
            let points = floats.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            arrays.push((a["name"].as_str().unwrap().to_string(), shape, points));
        }
        assert_eq!(at, blob.len(), "parity.bin has trailing bytes");
        Parity { arrays }
    }

    fn get(&self, name: &str) -> (usize, &[[f32; 3]]) {
        let (_, shape, data) = self.arrays.iter().find(|a| a.0 == name).unwrap();
        (shape[0], data)
    }
}

fn max_abs_diff(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
        .fold(0.0, f32::max)
}

fn options(backend: Backend, direction: Direction) -> RetargetOptions {
    RetargetOptions {
        backend,
        direction,
        ..RetargetOptions::default()
    }
}

fn check_backend(backend: Backend) {
    let parity = Parity::load();
    for (direction, input, expected) in [
        (Direction::AToB, "a_frames", "b_from_a"),
        (Direction::BToA, "b_frames", "a_from_b"),
    ] {
        let mut r = Retargeter::load(fixture(), options(backend, direction)).unwrap();
        let (frames, x) = parity.get(input);
        let (_, want) = parity.get(expected);
        assert_eq!(x.len(), frames * r.source_vertex_count());
        assert_eq!(want.len(), frames * r.target_vertex_count());

        let got = r.retarget_batch(x, frames).unwrap();
        let d = max_abs_diff(&got, want);
        println!(
            "{backend} {direction:?} batch of {frames}: max |Rust - onnxruntime-python| = {d:e}"
        );
        assert!(d <= TOLERANCE, "{backend} {direction:?}: {d}");

        let (vi, vo) = (r.source_vertex_count(), r.target_vertex_count());
        let mut one = vec![[0.0f32; 3]; vo];
        for f in 0..frames {
            r.retarget_frame_into(&x[f * vi..(f + 1) * vi], &mut one)
                .unwrap();
            let d = max_abs_diff(&one, &want[f * vo..(f + 1) * vo]);
            assert!(d <= TOLERANCE, "{backend} {direction:?} frame {f}: {d}");
        }
    }
}

#[test]
fn ort_matches_onnxruntime_python_both_directions() {
    check_backend(Backend::Ort);
}

#[test]
fn native_matches_onnxruntime_python_both_directions() {
    check_backend(Backend::Native);
}

#[cfg(feature = "tract")]
#[test]
fn tract_matches_onnxruntime_python_both_directions() {
    check_backend(Backend::Tract);
}

#[cfg(feature = "tract")]
#[test]
fn tract_matches_ort() {
    let parity = Parity::load();
    let (frames, x) = parity.get("a_frames");
    let mut o = Retargeter::load(fixture(), options(Backend::Ort, Direction::AToB)).unwrap();
    let mut t = Retargeter::load(fixture(), options(Backend::Tract, Direction::AToB)).unwrap();
    let d = max_abs_diff(
        &o.retarget_batch(x, frames).unwrap(),
        &t.retarget_batch(x, frames).unwrap(),
    );
    println!("max |ort - tract| = {d:e}");
    assert!(d <= TOLERANCE, "{d}");
}

#[test]
fn batches_split_and_frames_are_independent() {
    let parity = Parity::load();
    let (frames, x) = parity.get("a_frames");
    let mut whole = Retargeter::load(fixture(), RetargetOptions::default()).unwrap();
    let all = whole.retarget_batch(x, frames).unwrap();
    // One frame at a time through the batch path, and batches of two (2 + 1).
    let mut split = Retargeter::load(
        fixture(),
        RetargetOptions {
            max_batch: 2,
            ..RetargetOptions::default()
        },
    )
    .unwrap();
    let pieces = split.retarget_batch(x, frames).unwrap();
    assert!(max_abs_diff(&all, &pieces) <= 1e-5);
    // A frame's result does not depend on the rest of its batch: reverse the frames.
    let vi = whole.source_vertex_count();
    let vo = whole.target_vertex_count();
    let reversed: Vec<[f32; 3]> = (0..frames)
        .rev()
        .flat_map(|f| x[f * vi..(f + 1) * vi].to_vec())
        .collect();
    let back = whole.retarget_batch(&reversed, frames).unwrap();
    for f in 0..frames {
        let g = frames - 1 - f;
        assert!(max_abs_diff(&back[g * vo..(g + 1) * vo], &all[f * vo..(f + 1) * vo]) <= 1e-5);
    }
    // Zero frames in, zero frames out.
    assert!(whole.retarget_batch(&[], 0).unwrap().is_empty());
}

#[test]
fn bundle_tables_match_the_manifest() {
    let b = Bundle::load(&fixture()).unwrap();
    assert_eq!(b.a.vertex_count(), 324);
    assert_eq!(b.b.vertex_count(), 375);
    for c in [&b.a, &b.b] {
        assert_eq!(c.landmarks.len(), 88);
        assert_eq!(c.tables.assignment.len(), c.vertex_count());
        assert_eq!(c.tables.pooled_neighbors.node_count(), 88);
    }
    // The default backend (auto) is the native one for a graph it runs.
    let r = Retargeter::from_bundle(b, RetargetOptions::default()).unwrap();
    let text = r.describe();
    assert!(text.contains("native backend"), "{text}");
    println!("{text}");
}

/// The trained demo bundle (models/demo, once the trainer has written it): every backend of
/// this build gives the same frames, batch and per-frame; python/tests/test_engine_parity.py
/// checks it against onnxruntime-python and PyTorch.
#[test]
fn demo_bundle_backends_agree() {
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo");
    if !demo.join("faceret.json").is_file() {
        eprintln!("note: skipping: models/demo holds no bundle yet");
        return;
    }
    let mut backends = vec![Backend::Ort, Backend::Native];
    if Backend::Tract.is_available() {
        backends.push(Backend::Tract);
    }
    let mut outputs: Vec<Vec<[f32; 3]>> = Vec::new();
    for &backend in &backends {
        let mut r = Retargeter::load(&demo, options(backend, Direction::AToB)).unwrap();
        let (vi, vo) = (r.source_vertex_count(), r.target_vertex_count());
        assert_eq!((vi, vo), (3311, 3207));
        let rig = r.source().rest.clone();
        let mut frames = Vec::new();
        let mut shape = Vec::new();
        for f in 0..4 {
            let w: Vec<f32> = (0..rig.morph_targets.len())
                .map(|i| if (i + f) % 5 == 0 { 0.8 } else { 0.0 })
                .collect();
            rig.blend_into(&w, &mut shape);
            frames.extend_from_slice(&shape);
        }
        let batch = r.retarget_batch(&frames, 4).unwrap();
        let mut one = vec![[0.0f32; 3]; vo];
        r.retarget_frame_into(&frames[vi..2 * vi], &mut one)
            .unwrap();
        assert!(max_abs_diff(&one, &batch[vo..2 * vo]) <= TOLERANCE);
        // A retargeted face stays a face: within 5 cm of B's rest shape.
        let rest = &r.target().rest.positions;
        for f in 0..4 {
            let d = max_abs_diff(&batch[f * vo..(f + 1) * vo], rest);
            assert!(d < 5.0, "{backend} frame {f}: {d} from the rest shape");
        }
        outputs.push(batch);
    }
    for (b, out) in backends.iter().zip(&outputs).skip(1) {
        let d = max_abs_diff(out, &outputs[0]);
        println!("demo: max |{b} - ort| = {d:e}");
        assert!(d <= TOLERANCE, "{b}: {d}");
    }
}
