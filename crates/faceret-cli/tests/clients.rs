//! Every output form of `faceret run` in the programs people open it with: three.js's
//! GLTFLoader and AnimationMixer (tests/three_check.mjs, in Node) and Blender's glTF importer
//! (tests/blender_check.py, with the `bpy` module), on the engine_tiny fixture bundle, plain and
//! into the procedural avatar tests/fixtures/avatar_tiny (multi-mesh, skinned, metres), as
//! `.glb`, `.gltf`, quantised (KHR_mesh_quantization) and meshopt-compressed
//! (EXT_meshopt_compression, which three.js decodes with its MeshoptDecoder).
//!
//! For each form the weights the client plays and the face's world positions it shows at
//! several times must be what faceret's own reader says the file holds, and the Khronos
//! validator must find no error. The Blender half skips when no Python with `bpy` is found
//! (`$FACERET_BLENDER_PYTHON`, `$FACERET_BPY_PYTHON`, `$FACERET_BPY_VENV`, `$FACERET_VENV-bpy`, `.venv-bpy`; scripts/setup.sh
//! makes one) unless
//! `FACERET_REQUIRE_BLENDER=1`; the three.js half needs tests/node_modules (`npm ci`) unless
//! that is missing and `FACERET_REQUIRE_VALIDATOR` is not 1.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use faceret::io::gltf::load_gltf;
use faceret::io::gltf_write::write_glb;
use faceret::names::bind_curves;
use faceret::output::into::Avatar;
use faceret::{Animation, AnimationData, Mesh};
use serde_json::Value;

mod common;
use common::{engine_tiny, repo};

const FRAMES: usize = 40;
const FPS: f32 = 24.0;
/// Frames sampled in the clients.
const SAMPLES: [usize; 4] = [0, 7, 23, 39];

/// A take of the fixture's character A: its two targets moving, the jaw past its range at the
/// end (so the rig fit has something to clamp).
fn take(dir: &Path) -> PathBuf {
    let rig = load_gltf(&engine_tiny().join("a_rest.glb"), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    let mut values = Vec::new();
    for f in 0..FRAMES {
        let t = f as f32 / FPS;
        values.extend([0.6 + 0.6 * (2.5 * t).sin(), (5.0 * t).sin().max(0.0)]);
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
    write_glb(&path, &rig, &[anim]).unwrap();
    path
}

fn run(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_faceret"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("run faceret");
    assert!(
        out.status.success(),
        "faceret {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn require(var: &str) -> bool {
    std::env::var(var).as_deref() == Ok("1")
}

fn json_of(cmd: &mut Command, what: &str) -> Value {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {what}: {e}"));
    assert!(
        out.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or("");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("{what}: not JSON ({e}): {text}"))
}

fn node_available() -> bool {
    let ok = repo().join("tests/node_modules/three").exists()
        && repo().join("tests/node_modules/gltf-validator").exists();
    if !ok {
        let note = "three.js or the glTF validator is not installed (cd tests && npm ci)";
        assert!(!require("FACERET_REQUIRE_VALIDATOR"), "{note}");
        eprintln!("note: skipping the three.js checks: {note}");
    }
    ok
}

/// A Python that imports `bpy`, if there is one.
fn blender_python() -> Option<PathBuf> {
    let mut candidates = Vec::new();
    for var in ["FACERET_BLENDER_PYTHON", "FACERET_BPY_PYTHON"] {
        if let Ok(p) = std::env::var(var) {
            candidates.push(PathBuf::from(p));
        }
    }
    if let Ok(v) = std::env::var("FACERET_BPY_VENV") {
        candidates.push(PathBuf::from(format!("{v}/bin/python")));
    }
    if let Ok(v) = std::env::var("FACERET_VENV") {
        candidates.push(PathBuf::from(format!("{v}-bpy/bin/python")));
    }
    candidates.push(repo().join(".venv-bpy/bin/python"));
    let found = candidates.into_iter().find(|p| {
        p.is_file()
            && Command::new(p)
                .args(["-c", "import bpy"])
                .output()
                .is_ok_and(|o| o.status.success())
    });
    if found.is_none() {
        let note = "no Python with bpy (bash scripts/setup.sh makes $FACERET_VENV-bpy)";
        assert!(!require("FACERET_REQUIRE_BLENDER"), "{note}");
        eprintln!("note: skipping the Blender checks: {note}");
    }
    found
}

/// Weights by target name.
type Weights = HashMap<String, f32>;
/// Frames of positions.
type Frames = Vec<Vec<[f32; 3]>>;

/// What faceret's own reader says a file shows at frame `f`: per glTF mesh name, the weights by
/// target name, and the face mesh's world positions.
struct Expected {
    weights: Vec<HashMap<String, Weights>>,
    face: Frames,
    face_mesh: String,
}

/// The plain forms: one mesh "face" at the root.
fn expected_plain(file: &Path) -> Expected {
    let scene = load_gltf(file, FPS).unwrap();
    let mesh = scene.mesh.unwrap();
    let anim = &scene.animations[0];
    let (weights, face) = sample(&mesh, anim);
    let weights = weights
        .into_iter()
        .map(|w| HashMap::from([("face".to_string(), w)]))
        .collect();
    Expected {
        weights,
        face,
        face_mesh: "face".into(),
    }
}

/// The into forms: the avatar's face mesh in its own space (the head is at the root and at its
/// bind pose, so that is world space), weights of every mesh by its own target names.
fn expected_avatar(file: &Path, b_rest: &Mesh) -> Expected {
    let avatar = Avatar::load(file).unwrap();
    let face = avatar.find_face(&b_rest.positions, None).unwrap();
    let scene = load_gltf(file, FPS).unwrap();
    let anim = scene
        .animations
        .iter()
        .find(|a| a.name == "talk_retargeted")
        .expect("the retargeted animation");
    let (face_weights, positions) = sample(&face.placed, anim);
    let curves = match &anim.data {
        AnimationData::Weights { names, .. } => names.clone(),
        _ => panic!("weights"),
    };
    let mut weights = Vec::new();
    for (i, &f) in SAMPLES.iter().enumerate() {
        let row = anim.frame_weights(f).unwrap();
        let mut per_mesh = HashMap::from([(face.name.clone(), face_weights[i].clone())]);
        for other in ["Teeth", "EyeLeft", "EyeRight"] {
            let targets = avatar_target_names(&avatar, other);
            let w = targets
                .iter()
                .map(|t| {
                    let v = curves.iter().position(|c| c == t).map_or(0.0, |c| row[c]);
                    (t.clone(), v)
                })
                .collect();
            per_mesh.insert(other.to_string(), w);
        }
        weights.push(per_mesh);
    }
    Expected {
        weights,
        face: positions,
        face_mesh: face.name,
    }
}

fn avatar_target_names(avatar: &Avatar, mesh: &str) -> Vec<String> {
    let m = avatar.json()["meshes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == mesh)
        .unwrap();
    m["extras"]["targetNames"]
        .as_array()
        .map(|a| a.iter().map(|n| n.as_str().unwrap().to_string()).collect())
        .unwrap_or_default()
}

/// Weights by target name and positions of `mesh` at the sampled frames of `anim`.
fn sample(mesh: &Mesh, anim: &Animation) -> (Vec<Weights>, Frames) {
    let AnimationData::Weights { names, .. } = &anim.data else {
        panic!("weights expected")
    };
    let binding = bind_curves(names, mesh).unwrap();
    let mut weights = Vec::new();
    let mut positions = Vec::new();
    for &f in &SAMPLES {
        let w = binding.rig_weights(anim.frame_weights(f).unwrap());
        weights.push(
            mesh.morph_targets
                .iter()
                .zip(&w)
                .map(|(t, &x)| (t.name.clone(), x))
                .collect(),
        );
        let mut p = Vec::new();
        mesh.blend_into(&w, &mut p);
        positions.push(p);
    }
    (weights, positions)
}

/// The sample times: the key times for LINEAR keys; a quarter frame after them for the exact
/// form's STEP keys (which hold a frame until the next key).
fn times(step: bool) -> String {
    SAMPLES
        .iter()
        .map(|&f| {
            let t = f as f64 / f64::from(FPS);
            let t = if step { t + 0.25 / f64::from(FPS) } else { t };
            format!("{t}")
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// Compares a client's report with faceret's; returns (max weight difference, max position
/// difference).
fn compare(client: &str, report: &Value, expected: &Expected) -> (f32, f32) {
    let samples = report["samples"].as_array().expect("samples");
    assert_eq!(samples.len(), SAMPLES.len(), "{client}");
    let (mut dw, mut dp) = (0.0f32, 0.0f32);
    for (i, s) in samples.iter().enumerate() {
        for (mesh, want) in &expected.weights[i] {
            let got = &s["meshes"][mesh]["weights"];
            for (target, w) in want {
                let g = got[target]
                    .as_f64()
                    .unwrap_or_else(|| panic!("{client}: no weight {mesh}/{target}: {got}"))
                    as f32;
                if (g - w).abs() > 1e-5 {
                    eprintln!("{client}: sample {i} {mesh}/{target}: {g} vs faceret {w}");
                }
                dw = dw.max((g - w).abs());
            }
        }
        let got = s["meshes"][&expected.face_mesh]["positions"]
            .as_array()
            .unwrap_or_else(|| panic!("{client}: no positions of {}", expected.face_mesh));
        assert_eq!(got.len(), expected.face[i].len(), "{client}: vertex count");
        for (g, w) in got.iter().zip(&expected.face[i]) {
            for k in 0..3 {
                dp = dp.max((g[k].as_f64().unwrap() as f32 - w[k]).abs());
            }
        }
    }
    (dw, dp)
}

fn validator_errors(file: &Path) -> u64 {
    let r = json_of(
        Command::new("node")
            .arg(repo().join("tests/validate_gltf.mjs"))
            .arg(file),
        "the glTF validator",
    );
    r["numErrors"].as_u64().unwrap()
}

/// Whether Blender's importer reads the file: Blender 5.0's refuses EXT_meshopt_compression
/// ("Extension EXT_meshopt_compression is not available on this addon version").
fn blender_reads(file: Option<&Path>) -> bool {
    let meshopt = file.is_some_and(|f| {
        std::fs::read(f).is_ok_and(|b| b.windows(23).any(|w| w == b"EXT_meshopt_compression"))
    });
    if meshopt {
        eprintln!("note: Blender's glTF importer does not read EXT_meshopt_compression");
    }
    !meshopt
}

#[test]
fn every_output_form_plays_right_in_three_js_and_blender() {
    let dir = tempfile::tempdir().unwrap();
    let input = take(dir.path());
    let b_rest = load_gltf(&engine_tiny().join("b_rest.glb"), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    let node = node_available();
    let blender = blender_python();
    let tiny = repo().join("tests/fixtures/avatar_tiny");
    let avatar = tiny.join("avatar.glb");
    let avatar_gltf = tiny.join("avatar.gltf");
    let quantized = tiny.join("avatar_quantized.glb");
    let meshopt = tiny.join("avatar_meshopt.glb");
    let compact: &[&str] = &["--compact", "--components", "3"];
    let cases: [(&str, &[&str], Option<&Path>); 12] = [
        ("rig", &["--rig"], None),
        ("compact", compact, None),
        ("exact", &["--exact"], None),
        ("into_rig", &["--rig"], Some(&avatar)),
        ("into_compact", compact, Some(&avatar)),
        ("into_exact", &["--exact"], Some(&avatar)),
        ("into_gltf_rig", &["--rig"], Some(&avatar_gltf)),
        ("quantized_rig", &["--rig"], Some(&quantized)),
        ("quantized_compact", compact, Some(&quantized)),
        ("meshopt_rig", &["--rig"], Some(&meshopt)),
        ("meshopt_compact", compact, Some(&meshopt)),
        ("meshopt_exact", &["--exact"], Some(&meshopt)),
    ];
    let model = engine_tiny();
    let mut table = Vec::new();
    for (label, form, into) in cases {
        let out = dir.path().join(format!("{label}.glb"));
        let mut args = vec![
            "run",
            input.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--fps",
            "24",
        ];
        args.extend(form);
        if let Some(a) = into {
            args.extend(["--into", a.to_str().unwrap()]);
        }
        run(&args);
        let expected = match into {
            Some(_) => expected_avatar(&out, &b_rest),
            None => expected_plain(&out),
        };
        let step = form[0] == "--exact";
        // Positions agree to f32 rounding of the mesh's size (the avatar is in metres).
        let tolerance = if into.is_some() { 2e-6 } else { 2e-4 };
        let mut row = format!("{label:>17}:");
        if node {
            let input_errors = into.map_or(0, validator_errors);
            let errors = validator_errors(&out);
            assert!(
                errors <= input_errors,
                "{label}: {errors} validator errors (the input has {input_errors})"
            );
            let mut cmd = Command::new("node");
            cmd.arg(repo().join("tests/three_check.mjs"))
                .arg(&out)
                .args(["--times", &times(step), "--clip", "talk_retargeted"])
                .args(["--positions", &expected.face_mesh]);
            let report = json_of(&mut cmd, "tests/three_check.mjs");
            let (dw, dp) = compare("three.js", &report, &expected);
            row += &format!(" three.js weights {dw:.1e}, positions {dp:.1e};");
            assert!(dw <= 1e-5, "{label}: three.js weights differ by {dw}");
            assert!(
                dp <= tolerance,
                "{label}: three.js positions differ by {dp}"
            );
            let normals = &report["samples"][2]["meshes"][&expected.face_mesh]["normals"];
            row += &format!(
                " normals p99 {:.2}° (rest normals {:.2}°);",
                normals["p99"].as_f64().unwrap(),
                normals["rest_p99"].as_f64().unwrap()
            );
            // Morph normals follow the motion: far closer than the rest normals.
            if normals["rest_p99"].as_f64().unwrap() > 1.0 {
                assert!(
                    normals["p99"].as_f64().unwrap() < 0.5 * normals["rest_p99"].as_f64().unwrap(),
                    "{label}: {normals}"
                );
            }
        }
        if let Some(python) = blender.as_ref().filter(|_| blender_reads(into)) {
            let mut cmd = Command::new(python);
            cmd.arg(repo().join("tests/blender_check.py"))
                .arg(&out)
                .args(["--times", &times(step), "--fps", "24"])
                .args(["--clip", "talk_retargeted"])
                .args(["--positions", &expected.face_mesh]);
            let report = json_of(&mut cmd, "tests/blender_check.py");
            let (dw, dp) = compare("Blender", &report, &expected);
            row += &format!(" Blender weights {dw:.1e}, positions {dp:.1e}");
            assert!(dw <= 1e-5, "{label}: Blender weights differ by {dw}");
            assert!(dp <= tolerance, "{label}: Blender positions differ by {dp}");
        }
        table.push(row);
    }
    println!("{}", table.join("\n"));
}
