//! `faceret run` and `faceret bench` as a user runs them, on the untrained test-fixture bundle
//! tests/fixtures/engine_tiny: every output form plays the engine's frames at the source's times
//! within the error it prints (the exact form exactly), passes the Khronos validator, OBJ frames
//! match, outputs never replace what the run reads, and mistakes (wrong character, output over
//! an input, a take too long for the exact form) are errors that say so.

use std::path::{Path, PathBuf};
use std::process::Command;

use faceret::io::gltf::load_gltf;
use faceret::io::gltf_write::write_glb;
use faceret::{Animation, AnimationData, Mesh, RetargetOptions, Retargeter};
use serde_json::Value;

mod common;
use common::{engine_tiny, faceret, failed, ok, repo};

const FRAMES: usize = 70;
const FPS: f32 = 24.0;

/// Character A of the fixture with a weights animation of its two morph targets.
fn source_animation(dir: &Path) -> (PathBuf, Mesh, Animation) {
    let (rig, _) = {
        let s = load_gltf(&engine_tiny().join("a_rest.glb"), 30.0).unwrap();
        (s.mesh.unwrap(), s.animations)
    };
    let mut values = Vec::new();
    for f in 0..FRAMES {
        let t = f as f32 / FPS;
        values.extend([0.5 + 0.5 * (3.0 * t).sin(), (7.0 * t).sin().max(0.0)]);
    }
    let anim = Animation {
        name: "talk".into(),
        fps: FPS,
        data: AnimationData::Weights {
            names: vec!["jawOpen".into(), "eyeBlink_L".into()],
            values,
        },
    };
    let path = dir.join("talk.glb");
    write_glb(&path, &rig, std::slice::from_ref(&anim)).unwrap();
    (path, rig, anim)
}

/// What the library computes for the same frames (the reference for the CLI's output).
fn expected(rig: &Mesh, anim: &Animation) -> Vec<[f32; 3]> {
    let mut r = Retargeter::load(engine_tiny(), RetargetOptions::default()).unwrap();
    let mut frames = Vec::new();
    let mut shape = Vec::new();
    for f in 0..anim.frame_count() {
        anim.frame_shape(rig, f, &mut shape).unwrap();
        frames.extend_from_slice(&shape);
    }
    r.retarget_batch(&frames, anim.frame_count()).unwrap()
}

/// Every frame of the first animation of a GLB, sampled at the file's own key times.
fn sampled(path: &Path, fps: f32) -> (Mesh, Vec<Vec<[f32; 3]>>) {
    sampled_at(path, fps, None)
}

/// The frames `only` (all when `None`) of the first animation of a GLB.
fn sampled_at(path: &Path, fps: f32, only: Option<&[usize]>) -> (Mesh, Vec<Vec<[f32; 3]>>) {
    let scene = load_gltf(path, fps).unwrap();
    let mesh = scene.mesh.unwrap();
    let anim = &scene.animations[0];
    let all: Vec<usize> = (0..anim.frame_count()).collect();
    let mut frames = Vec::new();
    let mut shape = Vec::new();
    for &f in only.unwrap_or(&all) {
        anim.frame_shape(&mesh, f, &mut shape).unwrap();
        frames.push(shape.clone());
    }
    (mesh, frames)
}

fn max_dist(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f32::max)
}

fn validator_available() -> bool {
    if repo().join("tests/node_modules/gltf-validator").exists() {
        return true;
    }
    let note = "the Khronos glTF validator is not installed (cd tests && npm ci)";
    if std::env::var("FACERET_REQUIRE_VALIDATOR").as_deref() == Ok("1") {
        panic!("{note}, and FACERET_REQUIRE_VALIDATOR=1");
    }
    eprintln!("note: skipping the validator: {note}");
    false
}

fn validate(file: &Path) -> Value {
    let out = Command::new("node")
        .arg(repo().join("tests/validate_gltf.mjs"))
        .arg(file)
        .output()
        .expect("node");
    let report: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "validator output is not JSON ({e}): {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    println!("{}: {report}", file.display());
    report
}

#[test]
fn exact_output_plays_the_engines_frames_at_the_source_times() {
    let dir = tempfile::tempdir().unwrap();
    let (input, rig, anim) = source_animation(dir.path());
    let out_glb = dir.path().join("out.glb");
    let objs = dir.path().join("objs");
    let text = ok(&faceret(&[
        "run",
        input.to_str().unwrap(),
        "--model",
        engine_tiny().to_str().unwrap(),
        "-o",
        out_glb.to_str().unwrap(),
        "--obj-seq",
        objs.to_str().unwrap(),
        "--fps",
        "24",
        "--threads",
        "1",
        "--exact",
    ]));
    assert!(
        text.contains(&format!("retargeted {FRAMES} frames at 24 fps")),
        "{text}"
    );
    let want = expected(&rig, &anim);
    let (mesh, frames) = sampled(&out_glb, FPS);
    let target = load_gltf(&engine_tiny().join("b_rest.glb"), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    assert_eq!(mesh.vertex_count(), target.vertex_count());
    assert_eq!(mesh.triangles, target.triangles);
    assert_eq!(frames.len(), FRAMES);
    let vo = mesh.vertex_count();
    for (f, frame) in frames.iter().enumerate() {
        let d = max_dist(frame, &want[f * vo..(f + 1) * vo]);
        assert!(d <= 1e-5, "frame {f}: {d}");
    }
    // The OBJ frames are the same positions.
    let seq = faceret::io::objseq::load_obj_sequence(&objs).unwrap();
    let AnimationData::Shapes { positions, .. } = &seq.animations[0].data else {
        panic!("not shapes")
    };
    assert_eq!(positions.len(), FRAMES * vo);
    assert!(max_dist(positions, &want) <= 1e-5);
    assert_eq!(seq.mesh.unwrap().triangles, target.triangles);

    if validator_available() {
        let report = validate(&out_glb);
        assert_eq!(report["numErrors"], 0, "{report:#}");
    }
}

/// The largest error a run printed for `what` ("rig fit" or "compact"), in mm.
fn printed_max_mm(text: &str, what: &str) -> f32 {
    text.lines()
        .find(|l| l.starts_with(what))
        .and_then(|l| l.split(", max ").nth(1))
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no {what} error printed: {text}"))
}

#[test]
fn compact_output_stays_within_the_printed_error() {
    let dir = tempfile::tempdir().unwrap();
    let (input, rig, anim) = source_animation(dir.path());
    let out_glb = dir.path().join("compact.glb");
    // --units mm: the printed millimetres are the mesh's units.
    let text = ok(&faceret(&[
        "run",
        input.to_str().unwrap(),
        "--model",
        engine_tiny().to_str().unwrap(),
        "-o",
        out_glb.to_str().unwrap(),
        "--compact",
        "--components",
        "3",
        "--fps",
        "24",
        "--units",
        "mm",
    ]));
    let worst = printed_max_mm(&text, "compact");
    let want = expected(&rig, &anim);
    let (mesh, frames) = sampled(&out_glb, FPS);
    assert_eq!(
        mesh.morph_targets.len(),
        4,
        "the offset and three components"
    );
    assert_eq!(mesh.morph_targets[0].name, "faceret_offset");
    let vo = mesh.vertex_count();
    let mut seen = 0.0f32;
    for (f, frame) in frames.iter().enumerate() {
        seen = seen.max(max_dist(frame, &want[f * vo..(f + 1) * vo]));
    }
    println!("printed worst {worst}, measured {seen}");
    assert!(
        seen <= worst * 1.001 + 1e-7,
        "measured {seen} > printed {worst}"
    );
    // Two source motions: three components leave (almost) nothing out on this smooth model.
    assert!(worst < 0.05, "{worst}");
    // Weights Blender plays as they are: in [0, 1], the offset always on.
    let scene = load_gltf(&out_glb, FPS).unwrap();
    let AnimationData::Weights { names, values } = &scene.animations[0].data else {
        panic!("weights")
    };
    assert!(values.iter().all(|w| (0.0..=1.0).contains(w)), "{values:?}");
    let offset = names.iter().position(|n| n == "faceret_offset").unwrap();
    assert!(values.chunks(names.len()).all(|row| row[offset] == 1.0));
    if validator_available() {
        let report = validate(&out_glb);
        assert_eq!(report["numErrors"], 0, "{report:#}");
    }
}

#[test]
fn the_default_is_b_rig_and_its_residual_is_printed_honestly() {
    let dir = tempfile::tempdir().unwrap();
    let (input, rig, anim) = source_animation(dir.path());
    let out_glb = dir.path().join("rig.glb");
    let csv = dir.path().join("rig.csv");
    let text = ok(&faceret(&[
        "run",
        input.to_str().unwrap(),
        "--model",
        engine_tiny().to_str().unwrap(),
        "-o",
        out_glb.to_str().unwrap(),
        "--fps",
        "24",
        "--units",
        "mm",
        "--curves-out",
        csv.to_str().unwrap(),
    ]));
    assert!(
        text.contains("rig fit to the bundle's target rig (2 morph targets)"),
        "{text}"
    );
    let worst = printed_max_mm(&text, "rig fit");
    let want = expected(&rig, &anim);
    let (mesh, frames) = sampled(&out_glb, FPS);
    let target = load_gltf(&engine_tiny().join("b_rest.glb"), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    // B's own targets and names, nothing else.
    assert_eq!(mesh.morph_targets, target.morph_targets);
    let vo = mesh.vertex_count();
    let mut seen = 0.0f32;
    for (f, frame) in frames.iter().enumerate() {
        seen = seen.max(max_dist(frame, &want[f * vo..(f + 1) * vo]));
    }
    println!("printed residual {worst}, measured {seen}");
    assert!(
        seen <= worst * 1.001 + 1e-7,
        "measured {seen} > printed {worst}"
    );
    assert!(seen > 0.0, "an untrained model's motion is not in B's span");
    let scene = load_gltf(&out_glb, FPS).unwrap();
    let AnimationData::Weights { values, .. } = &scene.animations[0].data else {
        panic!("weights")
    };
    assert!(values.iter().all(|w| (0.0..=1.0).contains(w)));
    // The CSV holds the same weights under ARKit names and drives B's rig to the same frames.
    let header = std::fs::read_to_string(&csv).unwrap();
    let header = header.lines().next().unwrap();
    assert!(
        header.contains(",JawOpen,") && header.contains(",EyeBlinkLeft,"),
        "{header}"
    );
    let curves = faceret::io::livelink::load_livelink_csv(&csv).unwrap();
    assert_eq!(curves.fps, FPS);
    assert_eq!(curves.frame_count(), FRAMES);
    let mut shape = Vec::new();
    for f in [0, FRAMES / 2, FRAMES - 1] {
        curves.frame_shape(&target, f, &mut shape).unwrap();
        assert!(max_dist(&shape, &frames[f]) < 1e-4, "frame {f}");
    }
    if validator_available() {
        let report = validate(&out_glb);
        assert_eq!(report["numErrors"], 0, "{report:#}");
    }
}

#[test]
fn live_link_curves_drive_the_rig_and_the_default_output_sits_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig.glb");
    std::fs::copy(engine_tiny().join("a_rest.glb"), &rig).unwrap();
    let mut csv = String::from("Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft,TongueOut\n");
    for f in 0..12 {
        csv += &format!(
            "00:00:00:{:02}.000,3,{},{},0.2\n",
            f * 2,
            f as f32 / 11.0,
            0.3
        );
    }
    let take = dir.path().join("take.csv");
    std::fs::write(&take, csv).unwrap();
    let text = ok(&faceret(&[
        "run",
        rig.to_str().unwrap(),
        "--curves",
        take.to_str().unwrap(),
        "--model",
        engine_tiny().to_str().unwrap(),
    ]));
    let out = dir.path().join("rig_retargeted.glb");
    assert!(
        text.contains("rig_retargeted.glb") && out.is_file(),
        "{text}"
    );
    assert!(text.contains("retargeted 12 frames at 30 fps"), "{text}");
    let (_, frames) = sampled(&out, 30.0);
    assert_eq!(frames.len(), 12);
    assert!(
        max_dist(&frames[0], &frames[11]) > 1e-4,
        "the jaw curve moved nothing"
    );
}

#[test]
fn obj_frames_of_a_take_retarget_like_the_take() {
    let dir = tempfile::tempdir().unwrap();
    let (input, rig, anim) = source_animation(dir.path());
    // The take's frames as an OBJ sequence: sampled by the same sampler as the weights take.
    let objs = dir.path().join("take_objs");
    std::fs::create_dir(&objs).unwrap();
    let (mut shape, mut text) = (Vec::new(), String::new());
    for f in 0..FRAMES {
        anim.frame_shape(&rig, f, &mut shape).unwrap();
        faceret::output::obj::write_frame(&objs, &rig.triangles, &shape, f, &mut text).unwrap();
    }
    let run = |input: &Path, out: &Path| {
        ok(&faceret(&[
            "run",
            input.to_str().unwrap(),
            "--model",
            engine_tiny().to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--fps",
            "24",
            "--threads",
            "1",
            "--exact",
        ]))
    };
    let (from_weights, from_objs) = (dir.path().join("w.glb"), dir.path().join("o.glb"));
    run(&input, &from_weights);
    let text = run(&objs, &from_objs);
    assert!(
        text.contains(&format!("retargeted {FRAMES} frames at 24 fps")),
        "{text}"
    );
    let (_, a) = sampled(&from_weights, FPS);
    let (_, b) = sampled(&from_objs, FPS);
    assert_eq!(a.len(), FRAMES);
    assert_eq!(b.len(), FRAMES);
    for (f, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(max_dist(x, y) <= 1e-5, "frame {f}: {}", max_dist(x, y));
    }
}

#[test]
fn mistakes_are_errors_that_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let (input, _, _) = source_animation(dir.path());
    let model = engine_tiny();
    // The target character is not the bundle's source.
    let e = failed(&faceret(&[
        "run",
        model.join("b_rest.glb").to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "-o",
        dir.path().join("x.glb").to_str().unwrap(),
    ]));
    assert!(
        e.contains("b_rest.glb") && e.contains("375") && e.contains("324"),
        "{e}"
    );
    // Output over the input.
    let e = failed(&faceret(&[
        "run",
        input.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "-o",
        input.to_str().unwrap(),
    ]));
    assert!(e.contains("which this run reads"), "{e}");
    assert!(load_gltf(&input, 30.0).is_ok(), "the input was damaged");
    // No such bundle, no such animation, a missing tract build.
    let e = failed(&faceret(&[
        "run",
        input.to_str().unwrap(),
        "--model",
        "no/such",
    ]));
    assert!(e.contains("no/such"), "{e}");
    let e = failed(&faceret(&[
        "run",
        input.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--animation",
        "walk",
    ]));
    assert!(
        e.contains("no animation 'walk'") && e.contains("0 'talk'"),
        "{e}"
    );
    // Curves that drive none of the rig's morph targets: both files are named.
    let csv = dir.path().join("other.csv");
    std::fs::write(
        &csv,
        "Timecode,BlendShapeCount,Foo,Bar\n00:00:00:00.000,2,0.5,0.5\n",
    )
    .unwrap();
    let e = failed(&faceret(&[
        "run",
        model.join("a_rest.glb").to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
    ]));
    assert!(
        e.contains("other.csv on the rig")
            && e.contains("a_rest.glb")
            && e.contains("matches a morph target"),
        "{e}"
    );
    if !faceret::Backend::Tract.is_available() {
        let e = failed(&faceret(&[
            "run",
            input.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "--backend",
            "tract",
        ]));
        assert!(e.contains("--features tract"), "{e}");
    }
}

#[test]
fn bench_prints_latency_and_throughput() {
    let text = ok(&faceret(&[
        "bench",
        engine_tiny().to_str().unwrap(),
        "--frames",
        "20",
        "--batch",
        "8",
        "--seconds",
        "0.1",
        "--no-python",
        "--json",
        "--backend",
        "ort,native",
    ]));
    let v: Value = serde_json::from_str(&text).unwrap();
    let rows = v["rust"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let expect = [("ort", 1), ("ort", 2), ("native", 1), ("native", 2)];
    for (row, (backend, threads)) in rows.iter().zip(expect) {
        assert_eq!(row["backend"], backend);
        assert_eq!(row["threads"], threads);
        for k in ["batch1_median_ms", "batch1_p99_ms", "batch_ms_per_frame"] {
            assert!(row[k].as_f64().unwrap() > 0.0, "{k}: {row}");
        }
    }
    assert_eq!(v["a_vertices"], 324);
}

#[test]
fn a_wrong_onnx_runtime_library_says_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let (input, _, _) = source_animation(dir.path());
    let not_a_library = engine_tiny().join("faceret.json");
    for (value, expect) in [
        (
            "/no/such/libonnxruntime.so",
            "ORT_DYLIB_PATH is set to /no/such",
        ),
        (
            not_a_library.to_str().unwrap(),
            "is not an ONNX Runtime library",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_faceret"))
            .args([
                "run",
                input.to_str().unwrap(),
                "--backend",
                "ort",
                "--model",
            ])
            .arg(engine_tiny())
            .env("ORT_DYLIB_PATH", value)
            .output()
            .unwrap();
        let e = failed(&out);
        assert!(e.contains(expect) && e.contains("ORT_DYLIB_PATH"), "{e}");
    }
}

/// The trained demo bundle (models/demo, once the trainer has written it): `faceret run` on its
/// held-out test animation with the defaults (models/demo, the auto backend) gives the library's
/// frames at the source's times, and the GLB passes the Khronos validator. (Other backends on
/// the demo: engine_parity.rs; `--compact`: on the fixture, its PCA being slow in debug builds.)
#[test]
fn demo_bundle_retargets_its_test_take() {
    let demo = repo().join("models/demo");
    if !demo.join("faceret.json").is_file() {
        eprintln!("note: skipping: models/demo holds no bundle yet");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let exact = dir.path().join("exact.glb");
    let text = ok(&faceret(&[
        "run",
        "models/demo/source_test_anim.glb",
        "-o",
        exact.to_str().unwrap(),
        "--exact",
    ]));
    assert!(text.contains("onto 'target' (3207 vertices)"), "{text}");
    let source = load_gltf(&repo().join("models/demo/source_test_anim.glb"), 30.0).unwrap();
    let n = source.animations[0].frame_count();
    let some = [0, n / 2, n - 1];
    let (mesh, frames) = sampled_at(&exact, 30.0, Some(&some));
    assert_eq!(mesh.vertex_count(), 3207);
    assert_eq!(
        load_gltf(&exact, 30.0).unwrap().animations[0].frame_count(),
        n
    );
    let rig = source.mesh.unwrap();
    let mut r = Retargeter::load(&demo, RetargetOptions::default()).unwrap();
    let mut shape = Vec::new();
    let mut out = vec![[0.0f32; 3]; 3207];
    for (&f, got) in some.iter().zip(&frames) {
        source.animations[0]
            .frame_shape(&rig, f, &mut shape)
            .unwrap();
        r.retarget_frame_into(&shape, &mut out).unwrap();
        assert!(max_dist(got, &out) <= 1e-4, "frame {f}");
    }
    if validator_available() {
        let report = validate(&exact);
        assert_eq!(report["numErrors"], 0, "{report:#}");
    }
}

/// On the demo, B's own rig (the default output) holds the retargeted take: its fit stays as
/// close to the ground truth (the test take's weights on B) as the engine's raw frames do.
#[test]
fn demo_rig_output_is_as_close_to_the_ground_truth_as_the_engine() {
    let demo = repo().join("models/demo");
    if !demo.join("faceret.json").is_file() {
        eprintln!("note: skipping: models/demo holds no bundle yet");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (rig, exact) = (dir.path().join("rig.glb"), dir.path().join("exact.glb"));
    let text = ok(&faceret(&[
        "run",
        "models/demo/source_test_anim.glb",
        "-o",
        rig.to_str().unwrap(),
    ]));
    assert!(
        text.contains("rig fit to the bundle's target rig (18 morph targets)"),
        "{text}"
    );
    // The demo bundle's manifest records its units (`fit` writes them).
    assert!(
        text.contains("B's unit: cm (the bundle's manifest)"),
        "{text}"
    );
    ok(&faceret(&[
        "run",
        "models/demo/source_test_anim.glb",
        "-o",
        exact.to_str().unwrap(),
        "--exact",
    ]));
    let (_, gt) = sampled(&repo().join("models/demo/target_test_gt.glb"), 30.0);
    let mean = |path: &Path| {
        let (_, frames) = sampled(path, 30.0);
        assert_eq!(frames.len(), gt.len());
        let mut sum = 0.0f64;
        let mut count = 0usize;
        for (f, g) in frames.iter().zip(&gt) {
            for (p, q) in f.iter().zip(g) {
                sum += f64::from(max_dist(&[*p], &[*q]));
                count += 1;
            }
        }
        sum / count as f64
    };
    let (rig_error, exact_error) = (mean(&rig), mean(&exact));
    println!("mean error against the ground truth: rig {rig_error}, engine {exact_error} (cm)");
    assert!(
        rig_error <= 1.25 * exact_error,
        "rig {rig_error} vs engine {exact_error}"
    );
}
