//! Loaders on the shared data beside the project (`../shared`, see its README). Each test
//! skips with a note when the data is absent, so the project builds and tests without it.

use std::path::{Path, PathBuf};

use faceret::io::gltf::load_gltf;
use faceret::io::livelink::load_livelink_csv;
use faceret::io::obj::load_obj;
use faceret::io::objseq::load_obj_sequence;
use faceret::io::region::{select_component, select_parts};
use faceret::AnimationData;

fn shared(relative: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(relative);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipped: {} is absent", path.display());
        None
    }
}

const ICT_VERTICES: usize = 26719;
/// The face area of the ICT head: vertices 0..9409, 9230 quads (README of the shared data).
const ICT_FACE_VERTICES: u32 = 9409;
const ICT_FACE_QUADS: usize = 9230;

#[test]
fn ict_head_loads_with_its_materials() {
    let Some(path) = shared("ict-facekit/obj/generic_neutral_mesh.obj") else {
        return;
    };
    let mesh = load_obj(&path).unwrap();
    assert_eq!(mesh.vertex_count(), ICT_VERTICES);
    let materials: Vec<_> = mesh
        .parts
        .iter()
        .filter_map(|p| p.material.as_deref())
        .collect();
    assert_eq!(materials.len(), 12);
    assert_eq!(
        &materials[..4],
        ["M_Face", "M_BackHead", "M_GumsTongue", "M_Teeth"]
    );
    assert!(
        mesh.parts.iter().all(|p| p.name.is_empty()),
        "no o/g lines in the file"
    );
}

/// M_Face's vertices are exactly the face area 0..9408 of the shared `ict_face.npz`, and its
/// triangles are its quads split (0,1,2)+(0,2,3), quad by quad.
#[test]
fn ict_face_material_is_the_face_area() {
    let Some(path) = shared("ict-facekit/obj/generic_neutral_mesh.obj") else {
        return;
    };
    let mesh = load_obj(&path).unwrap();
    let face = select_parts(&mesh, &["M_Face".to_string()]).unwrap();
    assert_eq!(face.to_full, (0..ICT_FACE_VERTICES).collect::<Vec<_>>());
    assert_eq!(face.mesh.triangle_count(), 2 * ICT_FACE_QUADS);
    assert_eq!(face.mesh.triangles, mesh.triangles[..2 * ICT_FACE_QUADS]);
    assert_eq!(
        face.mesh.positions,
        mesh.positions[..ICT_FACE_VERTICES as usize]
    );
    for pair in face.mesh.triangles.chunks(2) {
        assert_eq!(pair[0][0], pair[1][0]);
        assert_eq!(pair[0][2], pair[1][1]);
    }
}

/// Face and back of the head share their seam vertices, so they form one component; the
/// eyes, teeth and the rest are separate pieces.
#[test]
fn ict_largest_component_is_face_and_back_of_head() {
    let Some(path) = shared("ict-facekit/obj/generic_neutral_mesh.obj") else {
        return;
    };
    let mesh = load_obj(&path).unwrap();
    let head = select_component(&mesh, None).unwrap();
    assert_eq!(head.to_full.len(), 14062);
    assert_eq!(head.full_to_region(0), Some(0));
    let parts: Vec<_> = head
        .mesh
        .parts
        .iter()
        .filter_map(|p| p.material.as_deref())
        .collect();
    assert_eq!(parts, ["M_Face", "M_BackHead"]);
    let teeth = select_component(&mesh, Some(20000)).unwrap();
    assert!(teeth.to_full.len() < 5000);
}

/// The three ICT heads share one topology, so they load as a 3-frame sequence (through
/// symbolic links in a temporary folder: the data is not copied).
#[cfg(unix)]
#[test]
fn ict_heads_load_as_an_obj_sequence() {
    let Some(dir) = shared("ict-facekit/obj") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    for (i, name) in ["generic_neutral_mesh", "jawOpen", "identity000"]
        .iter()
        .enumerate()
    {
        let link = tmp.path().join(format!("frame_{}.obj", [1, 2, 10][i]));
        std::os::unix::fs::symlink(dir.join(format!("{name}.obj")), link).unwrap();
    }
    let scene = load_obj_sequence(tmp.path()).unwrap();
    let animation = &scene.animations[0];
    assert_eq!(animation.frame_count(), 3);
    let AnimationData::Shapes {
        vertex_count,
        positions,
    } = &animation.data
    else {
        panic!("shapes expected");
    };
    assert_eq!(*vertex_count, ICT_VERTICES);
    let neutral = scene.mesh.unwrap();
    assert_eq!(positions[..ICT_VERTICES], neutral.positions[..]);
    let jaw = load_obj(&dir.join("jawOpen.obj")).unwrap();
    assert_eq!(positions[ICT_VERTICES..2 * ICT_VERTICES], jaw.positions[..]);
}

fn weights_of(path: &Path) -> (Vec<String>, Vec<f32>, f32, usize) {
    let animation = load_livelink_csv(path).unwrap();
    let frames = animation.frame_count();
    let AnimationData::Weights { names, values } = animation.data else {
        panic!("weights expected");
    };
    (names, values, animation.fps, frames)
}

#[test]
fn livelink_test_take_has_52_curves_at_30_fps() {
    let Some(path) = shared("livelinkface/alexdjulin/facial.csv") else {
        return;
    };
    let (names, values, fps, frames) = weights_of(&path);
    assert_eq!(names.len(), 52);
    assert_eq!(names[0], "EyeBlinkLeft");
    assert_eq!(names[51], "TongueOut");
    assert_eq!(fps, 30.0);
    assert_eq!(frames, 1913);
    assert!(values.iter().all(|v| (0.0..=1.0).contains(v)));
}

#[test]
fn livelink_short_take_is_60_fps() {
    let Some(path) = shared("livelinkface/jmtechart/MySlate_3_Jason_Millers_iPhone.csv") else {
        return;
    };
    let (names, _, fps, frames) = weights_of(&path);
    assert_eq!((names.len(), fps, frames), (52, 60.0, 328));
}

/// Every alexdjulin recording: 30 fps, 15,333 tracked frames in all (README), the tracking
/// losses of `S88-001` and `apfel` skipped.
#[test]
fn livelink_training_takes_load() {
    let Some(dir) = shared("livelinkface/alexdjulin") else {
        return;
    };
    let mut total = 0;
    for name in [
        "alex_rom_3",
        "alex_rom_4",
        "S07-001",
        "S88-001",
        "apfel",
        "facial",
    ] {
        let (names, _, fps, frames) = weights_of(&dir.join(format!("{name}.csv")));
        assert_eq!((names.len(), fps), (52, 30.0), "{name}");
        total += frames;
    }
    assert_eq!(total, 15_333);
}

/// Ready Player Me's own avatar as shipped: several morph-target accessors have no
/// `bufferView` (all zeros, which glTF 2.0 allows); it reads like any other file.
#[test]
fn ready_player_me_avatar_loads_with_its_zero_targets() {
    let Some(path) = shared("avatars/rpm-female-xr/FemaleAvatar_XR.glb") else {
        return;
    };
    let mesh = load_gltf(&path, 30.0).unwrap().mesh.unwrap();
    assert_eq!(mesh.vertex_count(), 10225);
    assert_eq!(mesh.morph_targets.len(), 52);
    let head = mesh
        .parts
        .iter()
        .find(|p| p.name == "Wolf3D_Head#0")
        .expect("the head's primitive");
    assert_eq!(head.triangle_count, 4082);
    let jaw = mesh
        .morph_targets
        .iter()
        .find(|t| t.name == "jawOpen")
        .unwrap();
    assert!(jaw.deltas.iter().any(|d| *d != [0.0; 3]), "jawOpen moves");
}
