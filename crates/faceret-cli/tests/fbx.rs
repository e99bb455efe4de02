//! FBX heads through Blender (`faceret::io::fbx`): `inspect` and `run --into` take an `.fbx`
//! made with Blender (`tests/make_fbx.py`) from the procedural avatar around the engine_tiny
//! bundle's B (`tests/fixtures/avatar_tiny`), binary in metres with Maya's `blendShape1.`
//! prefix and ASCII in centimetres with `shapes.`; the output is a GLB of the whole avatar
//! with the take on its face. Without a Python that imports `bpy` the Blender half skips
//! (fails with `FACERET_REQUIRE_BLENDER=1`); the errors are checked everywhere.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use faceret::{AnimationData, Mesh};

mod common;
use common::{engine_tiny, failed, mesh, ok, repo};

/// `faceret ARGS` with the FBX cache in `cache` and the environment `env` added.
fn faceret_with(cache: &Path, env: &[(&str, &str)], args: &[&str]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_faceret"));
    cmd.args(args)
        .current_dir(repo())
        .env("FACERET_CACHE", cache);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run faceret")
}

fn blender() -> Option<PathBuf> {
    let found = faceret::io::fbx::blender_python().ok();
    if found.is_none() {
        let note = "no Python with bpy (bash scripts/setup.sh makes $FACERET_VENV-bpy)";
        assert!(
            std::env::var("FACERET_REQUIRE_BLENDER").as_deref() != Ok("1"),
            "{note}"
        );
        eprintln!("note: skipping the Blender half: {note}");
    }
    found
}

/// An FBX of `tests/fixtures/avatar_tiny/avatar.glb` made by Blender (`tests/make_fbx.py`).
fn make_fbx(python: &Path, out: &Path, options: &[&str]) {
    let made = Command::new(python)
        .arg(repo().join("tests/make_fbx.py"))
        .arg(repo().join("tests/fixtures/avatar_tiny/avatar.glb"))
        .arg(out)
        .args(options)
        .output()
        .expect("run Blender's Python");
    assert!(
        made.status.success(),
        "tests/make_fbx.py failed: {}",
        String::from_utf8_lossy(&made.stderr)
    );
}

fn one_line(message: &str) -> &str {
    let line = message.trim_end();
    assert!(!line.contains('\n'), "not one line: {line}");
    line
}

#[test]
fn without_blender_an_fbx_gets_one_line_saying_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let fbx = dir.path().join("head.fbx");
    std::fs::write(&fbx, b"Kaydara FBX Binary  \0").unwrap();
    let missing = dir.path().join("no-python");
    let err = failed(&faceret_with(
        dir.path(),
        &[("FACERET_BLENDER_PYTHON", missing.to_str().unwrap())],
        &["inspect", fbx.to_str().unwrap()],
    ));
    let line = one_line(&err);
    assert!(
        line.contains("head.fbx") && line.contains("FACERET_BLENDER_PYTHON"),
        "{line}"
    );
}

/// The head of the avatar (`Head`, by mesh name) in a file as faceret reads it.
fn head(file: &Mesh) -> (Vec<[f32; 3]>, Vec<String>) {
    let part = file.parts.iter().find(|p| p.name == "Head#0").unwrap();
    let triangles = &file.triangles[part.first_triangle..part.first_triangle + part.triangle_count];
    let first = triangles.iter().flatten().min().copied().unwrap() as usize;
    let last = triangles.iter().flatten().max().copied().unwrap() as usize;
    let names = file.morph_targets.iter().map(|t| t.name.clone()).collect();
    (file.positions[first..=last].to_vec(), names)
}

#[test]
fn fbx_heads_open_and_take_the_animation_into_a_glb() {
    let Some(python) = blender() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let glb = repo().join("tests/fixtures/avatar_tiny/avatar.glb");
    let (want, want_names) = head(&mesh(&glb));
    let take = repo().join("tests/fixtures/engine_tiny/a_rest.glb");
    let talk = dir.path().join("talk.glb");
    write_take(&take, &talk);
    for (name, options, prefix) in [
        (
            "head_m.fbx",
            &["--prefix", "blendShape1.", "--unit", "m"][..],
            "blendShape1.",
        ),
        (
            "head_cm_ascii.fbx",
            &["--prefix", "shapes.", "--unit", "cm", "--ascii"][..],
            "shapes.",
        ),
    ] {
        let fbx = dir.path().join(name);
        make_fbx(&python, &fbx, options);
        let said = ok(&faceret_with(
            &cache,
            &[],
            &["inspect", fbx.to_str().unwrap()],
        ));
        assert!(said.contains("Head"), "{said}");
        // The head as Blender gives it: in metres whatever the file's unit, in the GLB's
        // vertex order, the shapes under their FBX names.
        let converted = faceret::io::load_mesh(&fbx_cached(&cache, &fbx)).unwrap();
        let (got, names) = head(&converted);
        assert_eq!(got.len(), want.len(), "{name}");
        let worst = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max))
            .fold(0.0, f32::max);
        assert!(worst < 1e-5, "{name}: head vertices {worst} m off");
        for n in &want_names {
            assert!(names.contains(&format!("{prefix}{n}")), "{name}: {n}");
        }

        // Into the FBX avatar: the output is the whole avatar as a GLB, the face animated.
        let out = dir.path().join(format!("{name}.animated.glb"));
        let said = ok(&faceret_with(
            &cache,
            &[],
            &[
                "run",
                talk.to_str().unwrap(),
                "--model",
                engine_tiny().to_str().unwrap(),
                "--rig",
                "--into",
                fbx.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
            ],
        ));
        assert!(said.contains("the animation drives 'Head'"), "{said}");
        let scene = faceret::io::gltf::load_gltf(&out, 30.0).unwrap();
        let anim = scene.animations.last().unwrap();
        let AnimationData::Weights { names, values } = &anim.data else {
            panic!("weights expected")
        };
        let jaw = names
            .iter()
            .position(|n| *n == format!("{prefix}jawOpen"))
            .unwrap_or_else(|| panic!("{name}: no {prefix}jawOpen in {names:?}"));
        let curve: Vec<f32> = values.chunks(names.len()).map(|w| w[jaw]).collect();
        let spread = curve.iter().copied().fold(f32::MIN, f32::max)
            - curve.iter().copied().fold(f32::MAX, f32::min);
        assert!(spread > 0.05, "{name}: jawOpen does not move: {curve:?}");
    }
}

/// The cached GLB of `fbx` (the conversion `inspect` made: no Blender runs here).
fn fbx_cached(cache: &Path, fbx: &Path) -> PathBuf {
    faceret::io::fbx::glb_of_fbx_in(fbx, &cache.join("fbx")).unwrap()
}

/// A take of the engine_tiny bundle's A: its jaw opening and closing.
fn write_take(rig: &Path, out: &Path) {
    let rig = mesh(rig);
    let frames = 24;
    let values: Vec<f32> = (0..frames)
        .flat_map(|f| {
            let t = f as f32 / 12.0;
            [0.5 + 0.5 * (3.0 * t).sin(), 0.0]
        })
        .collect();
    let anim = faceret::Animation {
        name: "talk".into(),
        fps: 24.0,
        data: AnimationData::Weights {
            names: vec!["jawOpen".into(), "eyeBlink_L".into()],
            values,
        },
    };
    faceret::io::gltf_write::write_glb(out, &rig, &[anim]).unwrap();
}
