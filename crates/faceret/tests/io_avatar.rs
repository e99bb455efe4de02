//! The avatar fixtures (tests/fixtures/make_avatar_fixtures.py): a multi-mesh, skinned avatar
//! in metres over centimetre data, and the same avatar quantised (KHR_mesh_quantization) and
//! meshopt-compressed with a WebP texture (EXT_meshopt_compression, EXT_texture_webp), both
//! made by glTF-Transform. Every form must read as the plain one, within quantisation.

use std::path::{Path, PathBuf};

use faceret::io::gltf::load_gltf;
use faceret::io::region::{face_piece, pieces, select_parts, Piece};
use faceret::landmarks::LandmarkFile;
use faceret::Mesh;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures")
        .join(name)
}

fn load(name: &str) -> Mesh {
    load_gltf(&fixture(name), 30.0).unwrap().mesh.unwrap()
}

const MESHES: [(&str, usize, usize); 6] = [
    ("AvatarHair", 50, 0),
    ("AvatarBody", 96, 0),
    ("AvatarHead", 333, 18),
    ("AvatarTeeth", 26, 1),
    ("EyeLeft", 52, 0),
    ("EyeRight", 52, 0),
];

fn summary(found: &[Piece]) -> Vec<(&str, usize, usize)> {
    found
        .iter()
        .map(|p| (p.name.as_str(), p.vertices, p.morph_targets.len()))
        .collect()
}

fn vertices<'m>(mesh: &'m Mesh, piece: &Piece) -> &'m [[f32; 3]] {
    let source = mesh.parts[piece.parts[0]].gltf.as_ref().unwrap();
    &mesh.positions[source.first_vertex..source.first_vertex + source.vertex_count]
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

#[test]
fn the_plain_avatar_lists_its_meshes_and_picks_the_face() {
    let mesh = load("avatar.glb");
    let found = pieces(&mesh);
    assert_eq!(summary(&found), MESHES);
    assert_eq!(face_piece(&mesh, &found), Some(2));
    // In metres: the head sits about 1.6–1.8 m up, the data being centimetres under a 0.01
    // scale and a -90° turn about X.
    let head = vertices(&mesh, &found[2]);
    let top = head.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
    assert!((1.6..1.85).contains(&top), "{top}");
    // The hair is not skinned: the Head joint's chain places it, on top of the head.
    let hair = vertices(&mesh, &found[0]);
    let lowest = hair.iter().map(|p| p[1]).fold(f32::MAX, f32::min);
    assert!((1.6..1.8).contains(&lowest), "{lowest}");
    assert!(mesh.parts[0].gltf.as_ref().unwrap().skin.is_none());
    assert_eq!(mesh.parts[2].gltf.as_ref().unwrap().skin, Some(0));
}

#[test]
fn the_quantised_avatar_reads_as_the_plain_one() {
    let plain = load("avatar.glb");
    let quantized = load("avatar_quantized.glb");
    assert_eq!(summary(&pieces(&quantized)), MESHES);
    assert_eq!(quantized.triangles, plain.triangles);
    let worst = plain
        .positions
        .iter()
        .zip(&quantized.positions)
        .map(|(a, b)| distance(*a, *b))
        .fold(0.0, f32::max);
    assert!(worst < 1e-4, "{worst} m");
    for (a, b) in plain.morph_targets.iter().zip(&quantized.morph_targets) {
        assert_eq!(a.name, b.name);
        let worst = a
            .deltas
            .iter()
            .zip(&b.deltas)
            .map(|(x, y)| distance(*x, *y))
            .fold(0.0, f32::max);
        assert!(worst < 1e-4, "{}: {worst} m", a.name);
    }
}

/// glTF-Transform's meshopt command also reorders each mesh's vertices for the GPU cache, so
/// vertices are matched to the plain file's by position, mesh by mesh.
#[test]
fn the_meshopt_avatar_with_a_webp_texture_reads_as_the_plain_one() {
    let plain = load("avatar.glb");
    let packed = load("avatar_anime.glb");
    let (plain_pieces, packed_pieces) = (pieces(&plain), pieces(&packed));
    assert_eq!(summary(&packed_pieces), MESHES);
    assert_eq!(face_piece(&packed, &packed_pieces), Some(2));
    for (a, b) in plain_pieces.iter().zip(&packed_pieces) {
        let (va, vb) = (vertices(&plain, a), vertices(&packed, b));
        let first_a = plain.parts[a.parts[0]].gltf.as_ref().unwrap().first_vertex;
        let first_b = packed.parts[b.parts[0]].gltf.as_ref().unwrap().first_vertex;
        let mut matched = vec![false; va.len()];
        for (j, q) in vb.iter().enumerate() {
            let (i, d) = va
                .iter()
                .enumerate()
                .map(|(i, p)| (i, distance(*p, *q)))
                .fold((0, f32::MAX), |best, x| if x.1 < best.1 { x } else { best });
            assert!(
                d < 2e-4,
                "{}: vertex {j} is {d} m from any original",
                b.name
            );
            assert!(
                !std::mem::replace(&mut matched[i], true),
                "{}: {i} twice",
                b.name
            );
            for (ta, tb) in plain.morph_targets.iter().zip(&packed.morph_targets) {
                let e = distance(ta.deltas[first_a + i], tb.deltas[first_b + j]);
                assert!(e < 2e-4, "{} {}: offset off by {e} m", b.name, ta.name);
            }
        }
    }
}

#[test]
fn the_face_is_selected_by_mesh_name_and_holds_the_landmarks() {
    let mesh = load("avatar_anime.glb");
    let face = select_parts(&mesh, &["AvatarHead".to_string()]).unwrap();
    assert_eq!(face.mesh.vertex_count(), 333);
    let mesh = load("avatar.glb");
    let face = select_parts(&mesh, &["AvatarHead".to_string()]).unwrap();
    let landmarks = LandmarkFile::load(&fixture("avatar_landmarks.json")).unwrap();
    for &i in &landmarks.indices {
        assert!(
            face.full_to_region(i as u32).is_some(),
            "landmark {i} is not on the face"
        );
    }
    let m = select_parts(&mesh, &["Face".to_string()])
        .unwrap_err()
        .to_string();
    assert!(
        m.contains("meshes/nodes 'AvatarHair', 'AvatarBody', 'AvatarHead'"),
        "{m}"
    );
}
