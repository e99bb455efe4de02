//! glTF loading on small files built here (`support/gltf_files.rs`): transforms, strips and
//! fans, merged and sparse morph targets, LINEAR/STEP/CUBICSPLINE weight animations, the three
//! containers (GLB, .gltf + .bin, data URI), accessors without a buffer view, extensions about
//! looks, meshopt-compressed views and skins. What the reader refuses is
//! `tests/io_gltf_refused.rs`.

#[path = "support/gltf_files.rs"]
mod gltf_files;

use faceret::io::gltf::load_gltf;
use gltf_files::{base64, close, glb, rich_scene, weights, write, write_glb, Builder, QUAD};
use serde_json::{json, Value};

#[test]
fn geometry_is_in_world_space_with_one_part_per_triangle_primitive() {
    let dir = tempfile::tempdir().unwrap();
    let (b, doc) = rich_scene();
    let scene = load_gltf(&write_glb(dir.path(), &b, doc), 4.0).unwrap();
    let mesh = scene.mesh.unwrap();
    assert_eq!(
        mesh.vertex_count(),
        12,
        "quad + strip + fan; points and the unused node skipped"
    );
    assert_eq!(
        mesh.positions[2],
        [2.0, 2.0, 10.0],
        "scaled by 2, then moved +10 z"
    );
    assert_eq!(
        mesh.positions[8],
        [5.0, 0.0, 0.0],
        "matrix translation +5 x"
    );
    assert_eq!(
        mesh.triangles,
        vec![
            [0, 1, 2],
            [0, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [9, 10, 8],
            [10, 11, 8]
        ]
    );
    let parts: Vec<_> = mesh
        .parts
        .iter()
        .map(|p| {
            (
                p.name.as_str(),
                p.material.as_deref(),
                p.first_triangle,
                p.triangle_count,
            )
        })
        .collect();
    assert_eq!(
        parts,
        vec![
            ("face#0", Some("skin"), 0, 2),
            ("face#1", None, 2, 2),
            ("teeth#0", None, 4, 2)
        ]
    );
}

#[test]
fn morph_targets_merge_by_name_and_turn_with_the_node() {
    let dir = tempfile::tempdir().unwrap();
    let (b, doc) = rich_scene();
    let mesh = load_gltf(&write_glb(dir.path(), &b, doc), 4.0)
        .unwrap()
        .mesh
        .unwrap();
    let names: Vec<_> = mesh.morph_targets.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["jawOpen", "blink"]);
    let jaw = &mesh.morph_targets[0].deltas;
    assert_eq!(
        jaw[0],
        [0.0, -2.0, 0.0],
        "scaled by the face node, not moved"
    );
    assert_eq!(jaw[4], [0.0; 3], "the strip primitive has no targets");
    assert_eq!(
        jaw[8],
        [0.0, 0.0, -1.0],
        "the teeth's jawOpen joins the face's"
    );
    let blink = &mesh.morph_targets[1].deltas;
    assert_eq!(blink[2], [0.0, 0.0, 2.0], "sparse value");
    assert_eq!(blink.iter().filter(|d| **d != [0.0; 3]).count(), 1);
}

#[test]
fn weight_animations_are_sampled_with_each_interpolation() {
    let dir = tempfile::tempdir().unwrap();
    let (b, doc) = rich_scene();
    let scene = load_gltf(&write_glb(dir.path(), &b, doc), 4.0).unwrap();
    assert_eq!(
        scene.animations.len(),
        3,
        "the translation-only animation is ignored"
    );

    let (names, values, frames) = weights(&scene, 0);
    assert_eq!(scene.animations[0].name, "linear");
    assert_eq!(names, ["jawOpen", "blink"]);
    assert_eq!(frames, 5);
    let expected = [0.0, 0.0, 0.25, 0.125, 0.5, 0.25, 0.75, 0.375, 1.0, 0.5];
    assert!(close(values, &expected), "{values:?}");

    let (names, values, frames) = weights(&scene, 1);
    assert_eq!((names, frames), (&["jawOpen".to_string()][..], 3));
    assert!(close(values, &[0.2, 0.2, 0.8]), "{values:?}");

    let (_, values, frames) = weights(&scene, 2);
    assert_eq!(frames, 9);
    assert!(
        close(&values[..5], &[0.0, 0.234375, 0.4375, 0.609375, 0.75]),
        "{values:?}"
    );
    assert!(close(&values[8..], &[1.0]), "{values:?}");
}

#[test]
fn gltf_with_bin_file_and_data_uri_load_like_glb() {
    let dir = tempfile::tempdir().unwrap();
    let (b, doc) = rich_scene();
    let from_glb = load_gltf(&write_glb(dir.path(), &b, doc.clone()), 30.0).unwrap();
    write(dir.path(), "scene data.bin", &b.bin);
    let text = serde_json::to_vec(&b.document(doc.clone(), Some("scene%20data.bin".into())));
    let from_bin = load_gltf(&write(dir.path(), "a.gltf", &text.unwrap()), 30.0).unwrap();
    let uri = format!("data:application/octet-stream;base64,{}", base64(&b.bin));
    let text = serde_json::to_vec(&b.document(doc, Some(uri))).unwrap();
    let from_uri = load_gltf(&write(dir.path(), "b.gltf", &text), 30.0).unwrap();
    assert_eq!(from_glb, from_bin);
    assert_eq!(from_glb, from_uri);
}

/// No scene (root nodes are used) and no POSITION `min`/`max` (nothing here needs them).
#[test]
fn a_minimal_file_without_scene_or_bounds_loads() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Builder::default();
    let positions = b.vec3(&QUAD[..3]);
    let accessor = b.accessors[positions].as_object_mut().unwrap();
    accessor.remove("min");
    accessor.remove("max");
    let doc = json!({"meshes": [{"primitives": [{"attributes": {"POSITION": positions}}]}],
                     "nodes": [{"mesh": 0}]});
    let path = write(dir.path(), "ok.glb", &glb(&b.document(doc, None), &b.bin));
    let scene = load_gltf(&path, 30.0).unwrap();
    assert_eq!(scene.mesh.unwrap().triangles, vec![[0, 1, 2]]);
}

/// glTF 2.0 allows an accessor without `bufferView`: its elements are zeros (Ready Player Me
/// writes its eyes' morph targets so). The `gltf` crate's validation refuses it (gltf-rs
/// issue 346); faceret reads it, like the Python reader.
#[test]
fn accessors_without_a_buffer_view_are_zeros() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Builder::default();
    let positions = b.vec3(&QUAD[..3]);
    let indices = b.u16s(&[0, 1, 2]);
    let zeros = b.accessor(json!({
        "componentType": 5126, "count": 3, "type": "VEC3",
        "min": [0.0, 0.0, 0.0], "max": [0.0, 0.0, 0.0]
    }));
    let moved = b.vec3(&[[0.0, 1.0, 0.0]; 3]);
    let doc = json!({
        "nodes": [{"mesh": 0}],
        "meshes": [{"extras": {"targetNames": ["lookUp", "jawOpen"]}, "primitives": [{
            "attributes": {"POSITION": positions}, "indices": indices,
            "targets": [{"POSITION": zeros}, {"POSITION": moved}]
        }]}]
    });
    let path = write_glb(dir.path(), &b, doc);
    let mesh = load_gltf(&path, 30.0).unwrap().mesh.unwrap();
    let names: Vec<_> = mesh.morph_targets.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["lookUp", "jawOpen"]);
    assert_eq!(mesh.morph_targets[0].deltas, vec![[0.0; 3]; 3]);
    assert_eq!(mesh.morph_targets[1].deltas, vec![[0.0, 1.0, 0.0]; 3]);
}

#[test]
fn extensions_about_looks_never_block_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let (mut b, doc) = rich_scene();
    let plain = load_gltf(&write_glb(dir.path(), &b, doc.clone()), 4.0).unwrap();
    let image =
        b.view(b"RIFF\x1a\0\0\0WEBPVP8L\x0d\0\0\0\x2f\0\0\0\x10\x07\x10\x11\x11\x88\x88\xfe\x07\0");
    let mut looks = doc.clone();
    looks["extensionsUsed"] = json!(["EXT_texture_webp", "KHR_texture_basisu", "VRMC_vrm"]);
    looks["extensionsRequired"] = json!(["EXT_texture_webp", "KHR_texture_basisu", "VRMC_vrm"]);
    looks["images"] = json!([{"bufferView": image, "mimeType": "image/webp"}]);
    looks["textures"] = json!([{"extensions": {"EXT_texture_webp": {"source": 0}}}]);
    looks["materials"][0]["pbrMetallicRoughness"] = json!({"baseColorTexture": {"index": 0}});
    looks["materials"][0]["extensions"] = json!({"KHR_materials_variants": {"bogus": true}});
    let path = write(
        dir.path(),
        "looks.glb",
        &glb(&b.document(looks, None), &b.bin),
    );
    let scene = load_gltf(&path, 4.0).unwrap();
    assert_eq!(scene.mesh, plain.mesh);
    assert_eq!(scene.animations, plain.animations);
    for (extension, words) in [
        (
            "KHR_draco_mesh_compression",
            "Draco-compressed geometry is not supported",
        ),
        ("KHR_meshopt_compression", "EXT_meshopt_compression is"),
    ] {
        let mut d = doc.clone();
        d["extensionsUsed"] = json!([extension]);
        d["extensionsRequired"] = json!([extension]);
        let path = write(
            dir.path(),
            "geometry.glb",
            &glb(&b.document(d, None), &b.bin),
        );
        let m = load_gltf(&path, 4.0).unwrap_err().to_string();
        assert!(m.contains("geometry.glb") && m.contains(words), "{m}");
    }
}

/// The rich scene's quad, indices and jaw target, stored through EXT_meshopt_compression:
/// compressed bytes in the GLB chunk, views on a data-less fallback buffer.
fn meshopt_scene(corrupt: bool, index_count: usize) -> (Vec<u8>, Value) {
    let quad = meshopt::encoding::encode_vertex_buffer(&QUAD).unwrap();
    let jaw = meshopt::encoding::encode_vertex_buffer(&[[0.0f32, -1.0, 0.0]; 4]).unwrap();
    let mut indices = meshopt::encoding::encode_index_buffer(&[0, 1, 2, 0, 2, 3], 4).unwrap();
    if corrupt {
        indices[0] = 0xff;
    }
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut fallback = 0;
    for (data, stride, count, mode) in [
        (&quad, 12, 4, "ATTRIBUTES"),
        (&jaw, 12, 4, "ATTRIBUTES"),
        (&indices, 2, index_count, "TRIANGLES"),
    ] {
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        views.push(json!({
            "buffer": 1, "byteOffset": fallback, "byteLength": stride * count,
            "extensions": {"EXT_meshopt_compression": {
                "buffer": 0, "byteOffset": bin.len(), "byteLength": data.len(),
                "byteStride": stride, "count": count, "mode": mode
            }}
        }));
        bin.extend_from_slice(data);
        fallback += (stride * count).div_ceil(4) * 4;
    }
    let doc = json!({
        "asset": {"version": "2.0"},
        "extensionsUsed": ["EXT_meshopt_compression"],
        "extensionsRequired": ["EXT_meshopt_compression"],
        "buffers": [{"byteLength": bin.len()},
                    {"byteLength": fallback,
                     "extensions": {"EXT_meshopt_compression": {"fallback": true}}}],
        "bufferViews": views,
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": index_count, "type": "SCALAR"}
        ],
        "meshes": [{"name": "face", "extras": {"targetNames": ["jawOpen"]},
                    "primitives": [{"attributes": {"POSITION": 0}, "indices": 2,
                                    "targets": [{"POSITION": 1}]}]}],
        "nodes": [{"mesh": 0, "scale": [2.0, 2.0, 2.0]}],
        "scenes": [{"nodes": [0]}]
    });
    (bin, doc)
}

#[test]
fn meshopt_compressed_views_decode_to_the_plain_data() {
    let dir = tempfile::tempdir().unwrap();
    let (bin, doc) = meshopt_scene(false, 6);
    let mesh = load_gltf(&write(dir.path(), "m.glb", &glb(&doc, &bin)), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    let doubled: Vec<[f32; 3]> = QUAD.iter().map(|p| p.map(|c| 2.0 * c)).collect();
    assert_eq!(mesh.positions, doubled);
    assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(mesh.morph_targets[0].deltas, vec![[0.0, -2.0, 0.0]; 4]);
    let (bin, doc) = meshopt_scene(true, 6);
    let m = load_gltf(&write(dir.path(), "corrupt.glb", &glb(&doc, &bin)), 30.0)
        .unwrap_err()
        .to_string();
    assert!(m.contains("corrupt.glb") && m.contains("malformed"), "{m}");
    let (bin, doc) = meshopt_scene(false, 5);
    let m = load_gltf(&write(dir.path(), "count.glb", &glb(&doc, &bin)), 30.0)
        .unwrap_err()
        .to_string();
    assert!(m.contains("not a multiple of 3"), "{m}");
    // Without the extension the fallback buffer has no data to read.
    let (bin, mut doc) = meshopt_scene(false, 6);
    doc["bufferViews"][0]["extensions"] = json!({});
    let m = load_gltf(&write(dir.path(), "plain.glb", &glb(&doc, &bin)), 30.0)
        .unwrap_err()
        .to_string();
    assert!(m.contains("outside its buffer"), "{m}");
}

/// A skinned quad whose node has a transform glTF ignores (translation 100 x), bound to two
/// joints under a root moved +1 y: joint 1 carries most weight, its bind pose scales by 3.
fn skinned_scene() -> (Builder, Value) {
    let mut b = Builder::default();
    let quad = b.vec3(&QUAD);
    let indices = b.u16s(&[0, 1, 2, 0, 2, 3]);
    let joints: Vec<u8> = [0u8, 1, 0, 0].repeat(4);
    let joints = b.view(&joints);
    let joints = b.accessor(
        json!({"bufferView": joints, "componentType": 5121, "count": 4,
                                  "type": "VEC4"}),
    );
    let weights = b.floats(&[0.25, 0.75, 0.0, 0.0].repeat(4), "SCALAR");
    b.accessors[weights]["type"] = json!("VEC4");
    b.accessors[weights]["count"] = json!(4);
    let identity = [
        1.0f32, 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
    ];
    let scale3 = [
        3.0f32, 0., 0., 0., 0., 3., 0., 0., 0., 0., 3., 0., 0., 0., 0., 1.,
    ];
    let ibm = b.floats(&[identity, scale3].concat(), "SCALAR");
    b.accessors[ibm]["type"] = json!("MAT4");
    b.accessors[ibm]["count"] = json!(2);
    let offsets = b.vec3(&[[0.0, 0.0, 1.0]; 4]);
    let doc = json!({
        "scenes": [{"nodes": [0, 3]}],
        "nodes": [
            {"name": "Armature", "translation": [0.0, 1.0, 0.0], "children": [1]},
            {"name": "Root", "children": [2]},
            {"name": "Head"},
            {"name": "FaceNode", "mesh": 0, "skin": 0, "translation": [100.0, 0.0, 0.0]}
        ],
        "skins": [{"joints": [1, 2], "inverseBindMatrices": ibm}],
        "meshes": [{"name": "Face", "extras": {"targetNames": ["jawOpen"]},
                    "primitives": [{"attributes": {"POSITION": quad, "JOINTS_0": joints,
                                                   "WEIGHTS_0": weights},
                                    "indices": indices, "targets": [{"POSITION": offsets}]}]}]
    });
    (b, doc)
}

#[test]
fn skinned_meshes_sit_where_their_bind_pose_puts_them() {
    let dir = tempfile::tempdir().unwrap();
    let (b, doc) = skinned_scene();
    let mesh = load_gltf(&write_glb(dir.path(), &b, doc.clone()), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    // Head's world (translate +1 y) × its inverse bind matrix (scale 3); the node's own +100 x
    // is ignored, as the glTF spec says for skinned meshes.
    let expected: Vec<[f32; 3]> = QUAD
        .iter()
        .map(|p| [3.0 * p[0], 3.0 * p[1] + 1.0, 3.0 * p[2]])
        .collect();
    assert_eq!(mesh.positions, expected);
    assert_eq!(mesh.morph_targets[0].deltas, vec![[0.0, 0.0, 3.0]; 4]);
    let source = mesh.parts[0].gltf.as_ref().unwrap();
    assert_eq!(
        (
            source.node,
            source.node_name.as_deref(),
            source.mesh,
            source.skin
        ),
        (3, Some("FaceNode"), 0, Some(0))
    );
    assert_eq!(
        (
            source.first_vertex,
            source.vertex_count,
            &source.targets[..]
        ),
        (0, 4, &[0][..])
    );
    assert_eq!(
        source.transform,
        [3.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 1.0, 0.0, 1.0]
    );
    // Without weights the node's transform is used; a joint past the skin is an error.
    let mut unweighted = doc.clone();
    let primitive = &mut unweighted["meshes"][0]["primitives"][0]["attributes"];
    primitive.as_object_mut().unwrap().remove("WEIGHTS_0");
    let mesh = load_gltf(&write_glb(dir.path(), &b, unweighted), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    assert_eq!(mesh.positions[1], [101.0, 0.0, 0.0]);
    let mut short = doc;
    short["skins"][0]["joints"] = json!([1]);
    let m = load_gltf(&write_glb(dir.path(), &b, short), 30.0)
        .unwrap_err()
        .to_string();
    assert!(
        m.contains("refers to joint 1 of a skin with 1 joints"),
        "{m}"
    );
}

#[test]
fn parts_say_which_node_and_mesh_they_came_from() {
    let dir = tempfile::tempdir().unwrap();
    let (b, doc) = rich_scene();
    let mesh = load_gltf(&write_glb(dir.path(), &b, doc), 4.0)
        .unwrap()
        .mesh
        .unwrap();
    let sources: Vec<_> = mesh
        .parts
        .iter()
        .map(|p| {
            let s = p.gltf.as_ref().unwrap();
            (
                s.node,
                s.node_name.as_deref(),
                s.mesh,
                s.primitive,
                s.first_vertex,
                s.vertex_count,
            )
        })
        .collect();
    assert_eq!(
        sources,
        [
            (1, Some("face"), 0, 0, 0, 4),
            (1, Some("face"), 0, 1, 4, 4),
            (2, Some("teeth"), 1, 0, 8, 4)
        ]
    );
    let face = mesh.parts[0].gltf.as_ref().unwrap();
    // root moves +10 z, face scales by 2: column-major
    assert_eq!(
        face.transform,
        [2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 10.0, 1.0]
    );
    assert_eq!(face.targets, [0, 1]);
    assert_eq!(mesh.parts[2].gltf.as_ref().unwrap().targets, [0]);
}
