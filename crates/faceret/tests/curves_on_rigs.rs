//! Live Link Face curves (ARKit names) drive a rig with ICT-style morph-target names.

use std::path::{Path, PathBuf};

use faceret::io::gltf::load_gltf;
use faceret::io::livelink::{load_livelink_csv, parse_livelink_csv};
use faceret::names::bind_curves;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

const HEADER: &str =
    "Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft,BrowInnerUp,TongueOut,HeadYaw\n";

#[test]
fn arkit_curves_move_the_demo_rig() {
    let rig = load_gltf(&repo().join("models/demo/source_rig.glb"), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    let text =
        format!("{HEADER}00:00:00:00.000,61,0,0,0,0,0\n00:00:00:02.000,61,1.02,0.5,0.25,1,0\n");
    let anim = parse_livelink_csv(&text, Path::new("inline.csv")).unwrap();
    let names = match &anim.data {
        faceret::AnimationData::Weights { names, .. } => names.clone(),
        _ => unreachable!("a CSV is a weights animation"),
    };
    let binding = bind_curves(&names, &rig).unwrap();
    assert_eq!(binding.unmatched, vec!["TongueOut".to_string()]);
    // BrowInnerUp drives both ICT halves.
    let driven: Vec<&str> = binding
        .pairs
        .iter()
        .map(|&(_, t)| rig.morph_targets[t].name.as_str())
        .collect();
    for n in ["jawOpen", "eyeBlink_L", "browInnerUp_L", "browInnerUp_R"] {
        assert!(driven.contains(&n), "{n} not driven: {driven:?}");
    }

    let mut rest = Vec::new();
    let mut open = Vec::new();
    anim.frame_shape(&rig, 0, &mut rest).unwrap();
    anim.frame_shape(&rig, 1, &mut open).unwrap();
    assert_eq!(rest, rig.positions, "all-zero curves give the rest shape");
    // JawOpen 1.02 is clamped to 1: frame 1 equals rest + jawOpen + 0.5 blink + 0.25 brows.
    let jaw = rig.morph_target_index("jawOpen").unwrap();
    let mut weights = vec![0.0; rig.morph_targets.len()];
    weights[jaw] = 1.0;
    weights[rig.morph_target_index("eyeBlink_L").unwrap()] = 0.5;
    weights[rig.morph_target_index("browInnerUp_L").unwrap()] = 0.25;
    weights[rig.morph_target_index("browInnerUp_R").unwrap()] = 0.25;
    let mut expected = Vec::new();
    rig.blend_into(&weights, &mut expected);
    assert_eq!(open, expected);
    assert_ne!(open, rest);
}

#[test]
fn a_recorded_take_drives_the_demo_rig() {
    let csv =
        repo().join("../shared/data/livelinkface/jmtechart/MySlate_3_Jason_Millers_iPhone.csv");
    if !csv.exists() {
        eprintln!("skipped: {} is not here", csv.display());
        return;
    }
    let rig = load_gltf(&repo().join("models/demo/target_rig.glb"), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    let anim = load_livelink_csv(&csv).unwrap();
    let mut shape = Vec::new();
    let mut moved = 0;
    for f in 0..anim.frame_count() {
        anim.frame_shape(&rig, f, &mut shape).unwrap();
        if shape != rig.positions {
            moved += 1;
        }
    }
    assert!(
        moved > anim.frame_count() / 2,
        "{moved} of {} frames moved",
        anim.frame_count()
    );
}
