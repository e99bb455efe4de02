//! The session as a whole, on the demo and fixture files: both views filled, the heatmap, the
//! engine on the right, bad files, a live feed.

use std::path::{Path, PathBuf};

use faceret::{Animation, AnimationData, Mesh};

use super::*;
use crate::render::ViewBuffers;
use crate::scene::FileRole;
use crate::shading::{heat_color, to_linear, TARGET_COLOR};

fn demo(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/demo")
        .join(name)
}

fn coloring(regions: bool, heatmap: bool) -> Coloring {
    Coloring {
        regions,
        heatmap,
        heat_max_mm: 5.0,
    }
}

#[test]
fn demo_source_and_ground_truth_fill_both_views() {
    let mut s = Session::new(10.0, true);
    s.open(&demo("source_test_anim.glb"), FileRole::Source)
        .unwrap();
    s.open(&demo("target_test_gt.glb"), FileRole::GroundTruth)
        .unwrap();
    assert_eq!(s.right(), Some(RightKind::GroundTruth));
    assert_eq!(s.timing(), (90, 30.0));
    assert!(s.landmarks_for(false).is_some() && s.landmarks_for(true).is_some());
    assert!(
        s.heatmap_status().is_err(),
        "the ground truth against itself is no heatmap"
    );
    let (mut left, mut right) = (ViewBuffers::default(), ViewBuffers::default());
    s.compute_left(10, false, &coloring(true, false), &mut left);
    let stats = s
        .compute_right(
            10,
            false,
            &left.positions,
            &coloring(true, true),
            &mut right,
        )
        .unwrap();
    assert_eq!(stats, None);
    assert_eq!(left.positions.len(), 3311);
    assert_eq!(right.positions.len(), 3207);
    assert_eq!(right.normals.len(), 3207);
    // Regions colour the vertices in many colours.
    let mut distinct: Vec<[u32; 3]> = left.colors.iter().map(|c| c.map(f32::to_bits)).collect();
    distinct.sort_unstable();
    distinct.dedup();
    assert!(distinct.len() > 40, "{} colours", distinct.len());
    let v0 = right.version;
    let before = right.positions.clone();
    s.compute_right(
        60,
        false,
        &left.positions,
        &coloring(false, false),
        &mut right,
    )
    .unwrap();
    assert_ne!(right.version, v0);
    assert_ne!(right.positions, before, "the ground truth moves");
    assert!(right.colors.iter().all(|&c| c == to_linear(TARGET_COLOR)));
    // The inputs are remembered (never written over).
    assert!(s
        .inputs
        .iter()
        .any(|p| p.ends_with("target_landmarks.json")));
}

#[test]
fn heatmap_of_a_retargeted_output_against_the_ground_truth() {
    // A stand-in "retargeted output": the ground truth's frames, shifted by 0.1 cm in x
    // on frame 20 only, written in the exact form (one morph target per frame).
    let gt_path = demo("target_test_gt.glb");
    let mut gt = Track::load(&gt_path).unwrap();
    let n = gt.vertex_count();
    let mut frames = Vec::new();
    let mut f = Vec::new();
    for i in 0..gt.frame_count() {
        gt.fill(i, &mut f);
        if i == 20 {
            for p in &mut f {
                p[0] += 0.1;
            }
        }
        frames.extend_from_slice(&f);
    }
    let anim = Animation {
        name: "out".into(),
        fps: 30.0,
        data: AnimationData::Shapes {
            vertex_count: n,
            positions: frames,
        },
    };
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("anim_retargeted.glb");
    let mut rest = gt.rig().clone();
    rest.morph_targets.clear();
    faceret::io::gltf_write::write_glb(&out_path, &rest, &[anim]).unwrap();

    let mut s = Session::new(10.0, true);
    s.open(&demo("source_test_anim.glb"), FileRole::Source)
        .unwrap();
    s.open(&gt_path, FileRole::GroundTruth).unwrap();
    s.open(&out_path, FileRole::Retargeted).unwrap();
    assert_eq!(s.right(), Some(RightKind::Retargeted));
    assert_eq!(
        s.right_options(),
        vec![RightKind::Retargeted, RightKind::GroundTruth]
    );
    s.heatmap_status().unwrap();
    // Landmarks of the target come from the ground truth's folder.
    assert!(s.landmarks_for(true).is_some());
    let mut buf = ViewBuffers::default();
    let c = coloring(false, true);
    let stats = s
        .compute_right(20, false, &[], &c, &mut buf)
        .unwrap()
        .unwrap();
    assert!(
        (stats.mean - 1.0).abs() < 1e-3 && (stats.max - 1.0).abs() < 1e-3,
        "{stats:?}"
    );
    let want = to_linear(heat_color(1.0 / 5.0));
    assert!(buf
        .colors
        .iter()
        .all(|col| (0..3).all(|c| (col[c] - want[c]).abs() < 1e-3)));
    let stats = s
        .compute_right(21, false, &[], &c, &mut buf)
        .unwrap()
        .unwrap();
    assert!(stats.max < 1e-3, "{stats:?}");
    let scale = s.error_scale(90).unwrap();
    assert!((scale - 1.0).abs() < 1e-3, "{scale}");
    // The user may still pick the ground truth.
    s.right_choice = Some(RightKind::GroundTruth);
    assert_eq!(s.right(), Some(RightKind::GroundTruth));
    assert!(s.heatmap_status().is_err());
}

/// The engine path end to end on the engine's test fixture (a tiny untrained bundle: the
/// plumbing, not the quality): a moving source on A, the right view from the engine.
#[test]
fn the_engine_drives_the_right_view_with_the_fixture_bundle() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny");
    if !dir.join(faceret::bundle::MANIFEST).is_file() {
        eprintln!("SKIPPED: no engine fixture bundle at {}", dir.display());
        return;
    }
    let bundle = Bundle::load(&dir).unwrap();
    let a = bundle.a.rest.clone();
    let nb = bundle.b.vertex_count();
    // The source: A's rest shape, its lower half pushed forward more in each frame.
    let mut frames = Vec::new();
    for f in 0..4 {
        frames.extend(a.positions.iter().map(|p| {
            let push = if p[1] < 0.0 { 0.3 * f as f32 } else { 0.0 };
            [p[0], p[1], p[2] + push]
        }));
    }
    let anim = Animation {
        name: "push".into(),
        fps: 30.0,
        data: AnimationData::Shapes {
            vertex_count: a.vertex_count(),
            positions: frames,
        },
    };
    let mut s = Session::new(10.0, false);
    s.source = Some(Track::new(None, "pushed A".into(), a, Some(anim)).unwrap());
    s.open_bundle(&dir).unwrap();
    if s.engine.is_none() {
        eprintln!("SKIPPED: the engine did not start: {:?}", s.engine_error);
        return;
    }
    assert!(s.engine_error.is_none(), "{:?}", s.engine_error);
    assert_eq!(s.right(), Some(RightKind::Engine));
    assert!(s.right_label().contains("engine"), "{}", s.right_label());
    assert!(s.landmarks_for(false).is_some() && s.landmarks_for(true).is_some());
    let (mut left, mut right) = (ViewBuffers::default(), ViewBuffers::default());
    let mut outs = Vec::new();
    for f in [0, 3] {
        s.compute_left(f, false, &coloring(true, false), &mut left);
        s.compute_right(
            f,
            false,
            &left.positions,
            &coloring(true, false),
            &mut right,
        )
        .unwrap();
        assert_eq!(right.positions.len(), nb);
        assert_eq!(right.normals.len(), nb);
        assert!(right.positions.iter().flatten().all(|c| c.is_finite()));
        outs.push(right.positions.clone());
    }
    assert_ne!(outs[0], outs[1], "another source frame, another output");
    // A cached frame comes back the same.
    s.compute_left(0, false, &coloring(false, false), &mut left);
    s.compute_right(
        0,
        false,
        &left.positions,
        &coloring(false, false),
        &mut right,
    )
    .unwrap();
    assert_eq!(right.positions, outs[0]);
    // A source of another size: the engine says so instead of running.
    let mut other = Session::new(10.0, false);
    other
        .open(&demo("source_test_anim.glb"), FileRole::Source)
        .unwrap();
    other.open_bundle(&dir).unwrap();
    match &other.engine_error {
        Some(EngineProblem::Source(faceret::Error::VertexCount { got, expected, .. })) => {
            assert_eq!((*got, *expected), (3311, 324));
        }
        e => panic!("not a vertex count problem: {e:?}"),
    }
    let err = other.engine_error.as_ref().unwrap().to_string();
    assert!(err.contains("3311") && err.contains("324"), "{err}");
    assert_ne!(other.right(), Some(RightKind::Engine));
}

#[test]
fn the_engine_drives_the_right_view_with_the_demo_bundle() {
    let dir = demo("");
    if !dir.join(faceret::bundle::MANIFEST).is_file() {
        eprintln!("SKIPPED: no demo bundle yet (models/demo/faceret.json)");
        return;
    }
    let mut s = Session::new(10.0, false);
    s.open(&demo("source_test_anim.glb"), FileRole::Source)
        .unwrap();
    s.open(&demo("target_test_gt.glb"), FileRole::GroundTruth)
        .unwrap();
    s.open_bundle(&dir).unwrap();
    if s.engine.is_none() {
        eprintln!("SKIPPED: the engine did not start: {:?}", s.engine_error);
        return;
    }
    assert!(s.engine_error.is_none(), "{:?}", s.engine_error);
    assert_eq!(s.right(), Some(RightKind::Engine));
    let n = s.bundle.as_ref().unwrap().b.vertex_count();
    assert!(
        s.landmarks_for(true).is_some(),
        "the bundle's target landmarks"
    );
    let (mut left, mut right) = (ViewBuffers::default(), ViewBuffers::default());
    let mut frames = Vec::new();
    for f in [10, 50] {
        s.compute_left(f, false, &coloring(false, false), &mut left);
        s.compute_right(
            f,
            false,
            &left.positions,
            &coloring(false, false),
            &mut right,
        )
        .unwrap();
        assert_eq!(right.positions.len(), n);
        assert!(right.positions.iter().flatten().all(|c| c.is_finite()));
        frames.push(right.positions.clone());
    }
    assert_ne!(
        frames[0], frames[1],
        "the retargeted target moves with the source"
    );
    if s.heatmap_status().is_ok() {
        let stats = s
            .compute_right(
                50,
                false,
                &left.positions,
                &coloring(false, true),
                &mut right,
            )
            .unwrap()
            .unwrap();
        assert!(stats.mean.is_finite() && stats.max >= stats.mean);
        eprintln!(
            "demo bundle, frame 50: mean {:.3} mm, max {:.3} mm",
            stats.mean, stats.max
        );
    }
}

#[test]
fn opening_bad_files_fails_with_their_names_and_keeps_the_session() {
    let mut s = Session::new(10.0, true);
    s.open(&demo("source_test_anim.glb"), FileRole::Source)
        .unwrap();
    let err = format!(
        "{:#}",
        s.open(Path::new("/nonexistent/x.glb"), FileRole::GroundTruth)
            .unwrap_err()
    );
    assert!(err.contains("/nonexistent/x.glb"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad_landmarks.json");
    std::fs::write(&bad, br#"{"scheme":"ibug68","indices":[1,2,3]}"#).unwrap();
    let err = format!("{:#}", s.open(&bad, FileRole::SourceLandmarks).unwrap_err());
    assert!(
        err.contains("bad_landmarks.json") && err.contains("68"),
        "{err}"
    );
    let err = format!("{:#}", s.open(dir.path(), FileRole::Bundle).unwrap_err());
    assert!(err.contains("faceret.json"), "{err}");
    let mut empty = Session::new(10.0, true);
    let err = empty.open(&demo("source_landmarks.json"), FileRole::SourceLandmarks);
    assert!(err.unwrap_err().to_string().contains("source mesh"));
    assert!(s.source.is_some());
    assert_eq!(s.right(), None);
}

#[test]
fn a_live_session_plays_the_feed_as_it_grows() {
    let bundle = Bundle::load(&demo("")).unwrap();
    let (a, b) = (bundle.a.rest.clone(), bundle.b.rest.clone());
    let feed = crate::live::LiveFeed::new(a.vertex_count(), b.vertex_count(), 1 << 24);
    let mut s = Session::live(
        feed.clone(),
        ("a (live)".into(), a.clone()),
        ("b (live)".into(), b.clone()),
    )
    .unwrap();
    assert_eq!(s.right(), Some(RightKind::Retargeted));
    // No frame yet: both at rest.
    let (mut left, mut right) = (ViewBuffers::default(), ViewBuffers::default());
    let plain = coloring(false, false);
    s.compute_left(0, false, &plain, &mut left);
    assert_eq!(left.positions, a.positions);
    for k in 0..3 {
        let moved = |m: &Mesh| -> Vec<[f32; 3]> {
            m.positions
                .iter()
                .map(|p| [p[0], p[1] + k as f32, p[2]])
                .collect()
        };
        feed.push(&moved(&a), &moved(&b));
    }
    feed.set_fps(30.0);
    assert_eq!(s.timing(), (3, 30.0));
    s.compute_left(2, false, &plain, &mut left);
    s.compute_right(2, false, &left.positions, &plain, &mut right)
        .unwrap();
    assert_eq!(left.positions[0][1], a.positions[0][1] + 2.0);
    assert_eq!(right.positions[5][1], b.positions[5][1] + 2.0);
    assert_eq!(right.normals.len(), b.vertex_count());
    // Past the newest frame: the newest.
    s.compute_left(99, false, &plain, &mut left);
    assert_eq!(left.positions[0][1], a.positions[0][1] + 2.0);
}

fn engine_tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny")
}

/// A whole avatar holding A of `bundle` as one object among others: an OBJ with A's rest mesh
/// as `Head` and a box as `Box` (so the file has more vertices than A).
fn avatar_of_a(bundle: &Bundle, dir: &Path) -> PathBuf {
    let a = &bundle.a.rest;
    let mut text = String::from("o Head\n");
    for p in &a.positions {
        text += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for t in &a.triangles {
        text += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    text += "o Box\n";
    let corners = (0..8).map(|i| [i & 1, (i >> 1) & 1, (i >> 2) & 1]);
    for c in corners {
        text += &format!("v {} {} {}\n", 5 + c[0], 5 + c[1], 5 + c[2]);
    }
    let n = a.vertex_count() + 1;
    for f in [
        [0, 1, 3],
        [0, 3, 2],
        [4, 6, 7],
        [4, 7, 5],
        [0, 4, 5],
        [0, 5, 1],
    ] {
        text += &format!("f {} {} {}\n", n + f[0], n + f[1], n + f[2]);
    }
    let path = dir.join("avatar.obj");
    std::fs::write(&path, text).unwrap();
    path
}

/// A whole avatar as the source opens as the mesh that is the bundle's A, picked by the
/// library's run workflow exactly as `faceret run` picks its input — whichever of the file and
/// the bundle is opened first — and the engine runs on it.
#[test]
fn a_whole_avatar_source_opens_as_the_character_faceret_run_picks() {
    use faceret::workflow::source::{read_character, BundleCharacter, SourceSpec};
    let dir = engine_tiny();
    let bundle = Bundle::load(&dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let avatar = avatar_of_a(&bundle, tmp.path());
    let na = bundle.a.vertex_count();
    let wanted = BundleCharacter::source(&bundle.a, false);
    let run_picks = read_character(&SourceSpec::new(&avatar), &wanted.wanted()).unwrap();
    assert_eq!(run_picks.mesh.vertex_count(), na);
    // The bundle first, then the avatar.
    let mut s = Session::new(10.0, false);
    s.open_bundle(&dir).unwrap();
    let summary = s.open(&avatar, FileRole::Source).unwrap();
    let source = s.source.as_ref().unwrap();
    assert_eq!(source.vertex_count(), na, "{summary}");
    assert_eq!(source.rig().positions, run_picks.mesh.positions);
    assert!(summary.contains("Head"), "the pick is said: {summary}");
    if s.engine.is_some() {
        assert!(s.engine_error.is_none(), "{:?}", s.engine_error);
        assert_eq!(s.right(), Some(RightKind::Engine));
    }
    // The avatar first (whole: no bundle says which mesh is A), then the bundle.
    let mut s = Session::new(10.0, true);
    s.open(&avatar, FileRole::Source).unwrap();
    assert_eq!(s.source.as_ref().unwrap().vertex_count(), na + 8);
    let opened = s.open_bundle(&dir).unwrap();
    let source = s.source.as_ref().unwrap();
    assert_eq!(source.vertex_count(), na, "{opened}");
    assert_eq!(source.rig().positions, run_picks.mesh.positions);
    assert!(opened.contains("Head"), "{opened}");
    assert!(
        s.landmarks_for(false).is_some(),
        "the bundle's landmarks fit A"
    );
}

/// A whole avatar on the right (its face is the bundle's B, in metres, tilted, with teeth,
/// eyes and a body) opens as B's mesh, as `--target-rig` picks it.
#[test]
fn a_whole_avatar_on_the_right_opens_as_the_bundles_target() {
    let dir = engine_tiny();
    let avatar = dir.join("../avatar_tiny/avatar.glb");
    let mut s = Session::new(10.0, true);
    s.open_bundle(&dir).unwrap();
    let nb = s.bundle.as_ref().unwrap().b.vertex_count();
    let summary = s.open(&avatar, FileRole::GroundTruth).unwrap();
    assert_eq!(s.gt.as_ref().unwrap().vertex_count(), nb, "{summary}");
    assert_eq!(s.right(), Some(RightKind::GroundTruth));
    assert!(
        s.landmarks_for(true).is_some(),
        "the bundle's landmarks fit B"
    );
}
