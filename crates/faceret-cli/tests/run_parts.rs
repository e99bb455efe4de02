//! `faceret run` on whole avatar files: the input (or rig with --curves) and `--target-rig` may
//! be avatars holding the bundle's character as one mesh among several, in another unit and
//! placement. On the engine_tiny fixture bundle and tests/fixtures/avatar_tiny (built around
//! the bundle's B: metres, tilted, at head height, skinned, with teeth, eyes and a body).

use std::path::{Path, PathBuf};

use faceret::io::gltf::load_gltf;
use faceret::output::similarity::Similarity;
use faceret::AnimationData;

mod common;
use common::{engine_tiny, faceret, failed, mesh, ok, repo};

fn avatar() -> PathBuf {
    repo().join("tests/fixtures/avatar_tiny/avatar.glb")
}

/// A Live Link Face take moving B's two shapes (the avatar names them eyeBlinkLeft, the bundle
/// eyeBlink_L: one ARKit shape).
fn take(dir: &Path) -> PathBuf {
    let mut text = String::from("Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft\n");
    for f in 0..9 {
        text += &format!(
            "00:00:00:{:02}.000,2,{},{}\n",
            2 * f,
            f as f32 / 8.0,
            1.0 - f as f32 / 8.0
        );
    }
    let path = dir.join("take.csv");
    std::fs::write(&path, text).unwrap();
    path
}

/// Positions of every frame of an exact-form output (its rest plus each frame's target).
fn exact_frames(path: &Path) -> Vec<Vec<[f32; 3]>> {
    let m = mesh(path);
    m.morph_targets
        .iter()
        .map(|t| {
            m.positions
                .iter()
                .zip(&t.deltas)
                .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]])
                .collect()
        })
        .collect()
}

fn max_difference(a: &[Vec<[f32; 3]>], b: &[Vec<[f32; 3]>]) -> f32 {
    assert_eq!(a.len(), b.len(), "frame counts");
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
        .fold(0.0, f32::max)
}

#[test]
fn an_avatar_as_input_is_its_character_mesh_carried_into_the_bundles_space() {
    let dir = tempfile::tempdir().unwrap();
    let csv = take(dir.path());
    let (plain, from_avatar) = (dir.path().join("plain.glb"), dir.path().join("avatar.glb"));
    let model = engine_tiny();
    let run = |rig: &Path, out: &Path| {
        faceret(&[
            "run",
            rig.to_str().unwrap(),
            "--curves",
            csv.to_str().unwrap(),
            "--reverse",
            "--exact",
            "--model",
            model.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
    };
    ok(&run(&engine_tiny().join("b_rest.glb"), &plain));
    let text = ok(&run(&avatar(), &from_avatar));
    assert!(
        text.contains(
            "using mesh 'Head' (375 vertices, 2 morph targets) of avatar.glb: its \
                       vertices are the bundle's target character's; other meshes: 'Teeth'"
        ),
        "{text}"
    );
    assert!(
        text.contains("scaled by 0.0100") && text.contains("carried into the bundle's space"),
        "{text}"
    );
    assert!(text.contains("EyeBlinkLeft → eyeBlinkLeft"), "{text}");
    // The same frames as from the bundle's own copy of the character (the avatar's is in
    // metres, tilted; A is in centimetres: f32 rounding of the carry).
    let d = max_difference(&exact_frames(&plain), &exact_frames(&from_avatar));
    assert!(d < 1e-3, "frames differ by {d} cm");
    // A part that is not the character is refused, saying what it has.
    let e = failed(&faceret(&[
        "run",
        avatar().to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "--reverse",
        "--source-part",
        "Teeth",
        "--model",
        model.to_str().unwrap(),
        "-o",
        from_avatar.to_str().unwrap(),
    ]));
    assert!(
        e.contains("'Teeth' has 128 vertices but the bundle's target character has 375"),
        "{e}"
    );
    // A file without the character lists its meshes.
    let e = failed(&faceret(&[
        "run",
        avatar().to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "-o",
        from_avatar.to_str().unwrap(),
    ]));
    assert!(
        e.contains("the bundle's source character ('fixture_a'")
            && e.contains("has 324 vertices and no mesh of this file does")
            && e.contains("'Head' (375 vertices, 2 morph targets)"),
        "{e}"
    );
}

#[test]
fn a_target_rig_avatar_gets_every_form_in_its_own_space() {
    let dir = tempfile::tempdir().unwrap();
    let csv = take(dir.path());
    let model = engine_tiny();
    let a_rig = engine_tiny().join("a_rest.glb");
    let run = |extra: &[&str], out: &Path| {
        let mut args = vec![
            "run",
            a_rig.to_str().unwrap(),
            "--curves",
            csv.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        ok(&faceret(&args))
    };
    let avatar_path = avatar();
    let rig = ["--target-rig", avatar_path.to_str().unwrap()];
    // Where the avatar holds B: its head as placed (metres, tilted, at head height).
    let b_rest = mesh(&engine_tiny().join("b_rest.glb"));
    let placed = faceret::output::into::Avatar::load(&avatar_path)
        .unwrap()
        .find_face(&b_rest.positions, None)
        .unwrap();
    let s = placed.fit.similarity.clone();
    assert!((s.scale - 0.01).abs() < 1e-6, "{s:?}");
    let to_avatar = |frames: Vec<Vec<[f32; 3]>>| -> Vec<Vec<[f32; 3]>> {
        frames
            .into_iter()
            .map(|f| f.into_iter().map(|p| s.apply(p)).collect())
            .collect()
    };
    // Exact: every frame, in the avatar's metres.
    let (plain, on_rig) = (dir.path().join("e0.glb"), dir.path().join("e1.glb"));
    run(&["--exact"], &plain);
    let text = run(&["--exact", rig[0], rig[1]], &on_rig);
    assert!(
        text.contains("note: --target-rig: using mesh 'Head' (375 vertices, 2 morph targets)"),
        "{text}"
    );
    let d = max_difference(&to_avatar(exact_frames(&plain)), &exact_frames(&on_rig));
    assert!(d < 2e-6, "exact frames differ by {d} m");
    // Compact: the targets carried the same way.
    let compact = |path: &Path| -> Vec<Vec<[f32; 3]>> {
        let scene = load_gltf(path, 30.0).unwrap();
        let m = scene.mesh.unwrap();
        let anim = &scene.animations[0];
        (0..anim.frame_count())
            .map(|f| {
                let mut p = Vec::new();
                m.blend_into(anim.frame_weights(f).unwrap(), &mut p);
                p
            })
            .collect()
    };
    let (plain, on_rig) = (dir.path().join("c0.glb"), dir.path().join("c1.glb"));
    run(&["--compact", "--components", "2"], &plain);
    run(&["--compact", "--components", "2", rig[0], rig[1]], &on_rig);
    let d = max_difference(&to_avatar(compact(&plain)), &compact(&on_rig));
    assert!(d < 2e-6, "compact frames differ by {d} m");
    // Rig: the same weights, on the avatar's head with its own target names.
    let (plain, on_rig) = (dir.path().join("r0.glb"), dir.path().join("r1.glb"));
    run(&["--rig"], &plain);
    run(&["--rig", rig[0], rig[1]], &on_rig);
    let weights = |p: &Path| match &load_gltf(p, 30.0).unwrap().animations[0].data {
        AnimationData::Weights { names, values } => (names.clone(), values.clone()),
        _ => panic!("weights"),
    };
    let ((n0, w0), (n1, w1)) = (weights(&plain), weights(&on_rig));
    assert_eq!(n0, ["jawOpen", "eyeBlink_L"]);
    assert_eq!(n1, ["jawOpen", "eyeBlinkLeft"]);
    assert!(w0.iter().zip(&w1).all(|(a, b)| (a - b).abs() < 1e-4));
    // The avatar's head by name; a name that is not B, or with nowhere to look, is refused.
    run(
        &["--rig", rig[0], rig[1], "--target-part", "HeadMesh"],
        &on_rig,
    );
    let e = failed(&faceret(&[
        "run",
        a_rig.to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "-o",
        on_rig.to_str().unwrap(),
        rig[0],
        rig[1],
        "--part",
        "Teeth",
    ]));
    assert!(
        e.contains("'Teeth' has 128 vertices but the bundle's target character has 375"),
        "{e}"
    );
    let e = failed(&faceret(&[
        "run",
        a_rig.to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "-o",
        on_rig.to_str().unwrap(),
        "--part",
        "Head",
    ]));
    assert!(e.contains("neither is given"), "{e}");
    let head = mesh(&on_rig);
    assert!(
        Similarity::fit(&placed.placed.positions, &head.positions)
            .unwrap()
            .relative_residual()
            < 1e-6
    );
}
