//! glTF loading on small files built here: transforms, strips and fans, merged and sparse morph
//! targets, LINEAR/STEP/CUBICSPLINE weight animations, the three containers (GLB, .gltf + .bin,
//! data URI), and malformed files that must be errors naming the file, never panics.

use std::path::{Path, PathBuf};

use faceret::io::gltf::load_gltf;
use faceret::io::Scene;
use faceret::AnimationData;
use serde_json::{json, Value};

/// Accumulates a binary buffer with its buffer views and accessors.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8]) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        self.views.push(json!({
            "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()
        }));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    fn accessor(&mut self, accessor: Value) -> usize {
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    fn floats(&mut self, data: &[f32], ty: &str) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|f| f.to_le_bytes()).collect();
        let view = self.view(&bytes);
        let width = match ty {
            "VEC3" => 3,
            "VEC2" => 2,
            _ => 1,
        };
        let mut a = json!({
            "bufferView": view, "componentType": 5126, "count": data.len() / width, "type": ty
        });
        if ty == "VEC3" {
            a["min"] = json!([-1e9, -1e9, -1e9]);
            a["max"] = json!([1e9, 1e9, 1e9]);
        }
        self.accessor(a)
    }

    fn vec3(&mut self, data: &[[f32; 3]]) -> usize {
        self.floats(&data.concat(), "VEC3")
    }

    fn u16s(&mut self, data: &[u16]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|i| i.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.accessor(json!({
            "bufferView": view, "componentType": 5123, "count": data.len(), "type": "SCALAR"
        }))
    }

    /// A VEC3 accessor of `count` zeros (no buffer view) with sparse replacements.
    fn sparse_vec3(&mut self, count: usize, indices: &[u16], values: &[[f32; 3]]) -> usize {
        let index_bytes: Vec<u8> = indices.iter().flat_map(|i| i.to_le_bytes()).collect();
        let value_bytes: Vec<u8> = values
            .concat()
            .iter()
            .flat_map(|f| f.to_le_bytes())
            .collect();
        let index_view = self.view(&index_bytes);
        let value_view = self.view(&value_bytes);
        self.accessor(json!({
            "componentType": 5126, "count": count, "type": "VEC3",
            "sparse": {
                "count": indices.len(),
                "indices": {"bufferView": index_view, "componentType": 5123},
                "values": {"bufferView": value_view}
            }
        }))
    }

    /// The document with this builder's buffer, views and accessors; the buffer's `uri` is
    /// `uri` (absent for GLB).
    fn document(&self, mut doc: Value, uri: Option<String>) -> Value {
        let mut buffer = json!({"byteLength": self.bin.len()});
        if let Some(uri) = uri {
            buffer["uri"] = json!(uri);
        }
        doc["asset"] = json!({"version": "2.0"});
        doc["buffers"] = json!([buffer]);
        doc["bufferViews"] = json!(self.views);
        doc["accessors"] = json!(self.accessors);
        doc
    }
}

fn glb(doc: &Value, bin: &[u8]) -> Vec<u8> {
    let mut json_chunk = serde_json::to_vec(doc).unwrap();
    while json_chunk.len() % 4 != 0 {
        json_chunk.push(b' ');
    }
    let mut bin_chunk = bin.to_vec();
    while bin_chunk.len() % 4 != 0 {
        bin_chunk.push(0);
    }
    let total = 12 + 8 + json_chunk.len() + 8 + bin_chunk.len();
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_chunk.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_chunk);
    out.extend_from_slice(&(bin_chunk.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin_chunk);
    out
}

fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

const QUAD: [[f32; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
];

/// Two meshes under three nodes, with merged morph targets and four animations.
fn rich_scene() -> (Builder, Value) {
    let mut b = Builder::default();
    let quad = b.vec3(&QUAD);
    let indices = b.u16s(&[0, 1, 2, 0, 2, 3]);
    let jaw = b.vec3(&[[0.0, -1.0, 0.0]; 4]);
    let blink = b.sparse_vec3(4, &[2], &[[0.0, 0.0, 1.0]]);
    let strip = b.vec3(&QUAD);
    let points = b.vec3(&QUAD);
    let fan = b.vec3(&QUAD);
    let teeth_jaw = b.vec3(&[[0.0, 0.0, -1.0]; 4]);
    let t01 = b.floats(&[0.0, 1.0], "SCALAR");
    let linear_out = b.floats(&[0.0, 0.0, 1.0, 0.5], "SCALAR");
    let t05 = b.floats(&[0.0, 0.5], "SCALAR");
    let step_out = b.floats(&[0.2, 0.8], "SCALAR");
    let t02 = b.floats(&[0.0, 2.0], "SCALAR");
    let cubic_out = b.floats(&[9.0, 0.0, 1.0, 0.0, 1.0, 9.0], "SCALAR");
    let move_out = b.floats(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], "VEC3");
    let doc = json!({
        "scene": 0,
        "scenes": [{"nodes": [0, 2]}],
        "nodes": [
            {"name": "root", "translation": [0.0, 0.0, 10.0], "children": [1]},
            {"name": "face", "scale": [2.0, 2.0, 2.0], "mesh": 0},
            {"name": "teeth", "mesh": 1, "matrix": [
                1.0, 0.0, 0.0, 0.0,  0.0, 1.0, 0.0, 0.0,  0.0, 0.0, 1.0, 0.0,  5.0, 0.0, 0.0, 1.0
            ]},
            {"name": "unused", "mesh": 1}
        ],
        "materials": [{"name": "skin"}],
        "meshes": [
            {
                "name": "face",
                "extras": {"targetNames": ["jawOpen", "blink"]},
                "primitives": [
                    {"attributes": {"POSITION": quad}, "indices": indices, "material": 0,
                     "targets": [{"POSITION": jaw}, {"POSITION": blink}]},
                    {"attributes": {"POSITION": strip}, "mode": 5},
                    {"attributes": {"POSITION": points}, "mode": 0}
                ]
            },
            {
                "name": "teeth",
                "extras": {"targetNames": ["jawOpen"]},
                "primitives": [
                    {"attributes": {"POSITION": fan}, "mode": 6,
                     "targets": [{"POSITION": teeth_jaw}]}
                ]
            }
        ],
        "animations": [
            {"name": "linear", "samplers": [
                {"input": t01, "output": linear_out},
                {"input": t01, "output": move_out}
             ], "channels": [
                {"sampler": 0, "target": {"node": 1, "path": "weights"}},
                {"sampler": 1, "target": {"node": 0, "path": "translation"}}
             ]},
            {"name": "step", "samplers": [
                {"input": t05, "output": step_out, "interpolation": "STEP"}
             ], "channels": [{"sampler": 0, "target": {"node": 2, "path": "weights"}}]},
            {"name": "cubic", "samplers": [
                {"input": t02, "output": cubic_out, "interpolation": "CUBICSPLINE"}
             ], "channels": [{"sampler": 0, "target": {"node": 2, "path": "weights"}}]},
            {"name": "rigid", "samplers": [{"input": t01, "output": move_out}],
             "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}]}
        ]
    });
    (b, doc)
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn write_glb(dir: &Path, b: &Builder, doc: Value) -> PathBuf {
    write(dir, "scene.glb", &glb(&b.document(doc, None), &b.bin))
}

fn close(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
}

fn weights(scene: &Scene, index: usize) -> (&[String], &[f32], usize) {
    let a = &scene.animations[index];
    let AnimationData::Weights { names, values } = &a.data else {
        panic!("weights expected");
    };
    (names, values, a.frame_count())
}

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

/// A minimal one-triangle file, changed by `edit` before it is written as `name`.
fn broken(dir: &Path, name: &str, edit: impl FnOnce(&mut Builder, &mut Value)) -> String {
    let mut b = Builder::default();
    let positions = b.vec3(&QUAD[..3]);
    let indices = b.u16s(&[0, 1, 2]);
    let mut doc = json!({
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": positions}, "indices": indices}]}]
    });
    edit(&mut b, &mut doc);
    let path = write(dir, name, &glb(&b.document(doc, None), &b.bin));
    let result = load_gltf(&path, 30.0);
    let message = result.expect_err("must be an error").to_string();
    assert!(
        message.contains(name),
        "message does not name the file: {message}"
    );
    message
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

#[test]
fn files_without_triangles_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let m = broken(dir.path(), "points.glb", |_, doc| {
        doc["meshes"][0]["primitives"][0]["mode"] = json!(0);
    });
    assert!(
        m.contains("no triangle mesh primitive with POSITION"),
        "{m}"
    );
    let m = broken(dir.path(), "nomesh.glb", |_, doc| {
        doc["nodes"][0] = json!({});
    });
    assert!(
        m.contains("no triangle mesh primitive with POSITION"),
        "{m}"
    );
}

#[test]
fn bad_indices_and_layouts_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let m = broken(dir.path(), "index.glb", |b, doc| {
        let i = b.u16s(&[0, 1, 7]);
        doc["meshes"][0]["primitives"][0]["indices"] = json!(i);
    });
    assert!(m.contains("index 7"), "{m}");
    let m = broken(dir.path(), "vec2.glb", |b, doc| {
        let p = b.floats(&[0.0; 6], "VEC2");
        b.accessors[p]["min"] = json!([0.0, 0.0, 0.0]);
        b.accessors[p]["max"] = json!([0.0, 0.0, 0.0]);
        doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(p);
    });
    assert!(m.contains("Vec2"), "{m}");
    let m = broken(dir.path(), "float_indices.glb", |b, doc| {
        let i = b.floats(&[0.0, 1.0, 2.0], "SCALAR");
        doc["meshes"][0]["primitives"][0]["indices"] = json!(i);
    });
    assert!(m.contains("unsigned integer"), "{m}");
    broken(dir.path(), "position_index.glb", |_, doc| {
        doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(99);
    });
    broken(dir.path(), "zero_count.glb", |b, _| {
        b.accessors[1]["count"] = json!(0);
    });
    broken(dir.path(), "overrun.glb", |b, _| {
        b.accessors[0]["count"] = json!(1_000_000_000_000u64);
    });
    broken(dir.path(), "stride.glb", |b, _| {
        b.views[0]["byteStride"] = json!(4);
    });
    broken(dir.path(), "view.glb", |b, _| {
        b.views[0]["byteOffset"] = json!(u64::MAX / 2);
    });
}

#[test]
fn bad_morph_targets_and_animations_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let m = broken(dir.path(), "target.glb", |b, doc| {
        let t = b.vec3(&QUAD);
        doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
    });
    assert!(m.contains("4 offsets for 3 vertices"), "{m}");
    let m = broken(dir.path(), "sparse.glb", |b, doc| {
        let t = b.sparse_vec3(3, &[5], &[[1.0; 3]]);
        doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
    });
    assert!(m.contains("sparse index 5"), "{m}");
    let m = broken(dir.path(), "outputs.glb", |b, doc| {
        let t = b.vec3(&QUAD[..3]);
        doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
        let input = b.floats(&[0.0, 1.0], "SCALAR");
        let output = b.floats(&[0.0, 1.0, 2.0], "SCALAR");
        doc["animations"] = json!([{"samplers": [{"input": input, "output": output}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    });
    assert!(m.contains("3 outputs for 2 keys"), "{m}");
    let m = broken(dir.path(), "times.glb", |b, doc| {
        let t = b.vec3(&QUAD[..3]);
        doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
        let input = b.floats(&[1.0, 0.0], "SCALAR");
        let output = b.floats(&[0.0, 1.0], "SCALAR");
        doc["animations"] = json!([{"samplers": [{"input": input, "output": output}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    });
    assert!(m.contains("increasing"), "{m}");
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

/// A file with a problem in each of hundreds of accessors gets one short line: the first few
/// problems and a count, not every one.
#[test]
fn many_problems_make_one_short_line() {
    let dir = tempfile::tempdir().unwrap();
    let m = broken(dir.path(), "many.glb", |b, _| {
        for _ in 0..200 {
            b.accessor(json!({"componentType": 1, "count": 3, "type": "VEC3"}));
        }
    });
    assert!(
        m.contains("invalid glTF: accessors[2].componentType"),
        "{m}"
    );
    assert!(m.contains("and 197 more problems"), "{m}");
    assert!(m.len() < 400, "{} characters: {m}", m.len());
    assert!(!m.contains('\n'), "{m}");
}

#[test]
fn unreadable_containers_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in [
        ("garbage.gltf", b"not json at all".to_vec()),
        ("short.glb", b"glTF\x02\0\0\0\x04\0\0\0".to_vec()),
        ("truncated.glb", b"glTF\x02\0\0\0\xff\0\0\0JSON".to_vec()),
        (
            "uri.gltf",
            br#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":4,"uri":"%FF%FE.bin"}]}"#
                .to_vec(),
        ),
        (
            "missing_bin.gltf",
            br#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":8,"uri":"nope.bin"}]}"#
                .to_vec(),
        ),
    ] {
        let path = write(dir.path(), name, &bytes);
        let m = load_gltf(&path, 30.0).unwrap_err().to_string();
        assert!(m.contains(name), "{m}");
    }
    let m = load_gltf(&dir.path().join("absent.glb"), 30.0)
        .unwrap_err()
        .to_string();
    assert!(m.contains("absent.glb"), "{m}");
    let (b, doc) = rich_scene();
    let m = load_gltf(&write_glb(dir.path(), &b, doc), 0.0)
        .unwrap_err()
        .to_string();
    assert!(m.contains("scene.glb"), "{m}");
}

// ---------------------------------------------------------------------------------------------
// Buffer URIs, the decoding budget, extensions, meshopt, skins
// ---------------------------------------------------------------------------------------------

/// A one-triangle .gltf in `dir` whose buffer is `uri` with `length` bytes.
fn gltf_with_uri(dir: &Path, name: &str, uri: &str, length: u64) -> PathBuf {
    let doc = json!({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": uri, "byteLength": length}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}]
    });
    write(dir, name, &serde_json::to_vec(&doc).unwrap())
}

fn triangle_bytes() -> Vec<u8> {
    QUAD[..3]
        .iter()
        .flatten()
        .flat_map(|f| f.to_le_bytes())
        .collect()
}

/// Runs `load_gltf` on another thread: a regression that opens a FIFO must fail the test, not
/// hang it.
fn load_within(path: &Path, seconds: u64) -> faceret::Result<Scene> {
    let (send, receive) = std::sync::mpsc::channel();
    let path = path.to_path_buf();
    std::thread::spawn(move || {
        let _ = send.send(load_gltf(&path, 30.0));
    });
    receive
        .recv_timeout(std::time::Duration::from_secs(seconds))
        .expect("load_gltf did not return: it blocked on the buffer")
}

#[test]
fn buffer_uris_must_name_regular_files_inside_the_gltf_folder() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("model");
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    write(&dir, "tri.bin", &triangle_bytes());
    let secret = write(root.path(), "secret.bin", &[7u8; 4321]);
    for uri in ["tri.bin", "./tri.bin", "sub/../tri.bin", "tri%2Ebin"] {
        let path = gltf_with_uri(&dir, "ok.gltf", uri, 36);
        let mesh = load_within(&path, 10).unwrap().mesh.unwrap();
        assert_eq!(mesh.positions, QUAD[..3].to_vec(), "{uri}");
    }
    let refused = [
        ("/etc/passwd", "leads outside the glTF's folder"),
        ("/dev/zero", "leads outside the glTF's folder"),
        ("../secret.bin", "leads outside the glTF's folder"),
        ("sub/../../secret.bin", "leads outside the glTF's folder"),
        ("file:///etc/passwd", "only data: URIs and relative paths"),
        (
            "http://localhost/a.bin",
            "only data: URIs and relative paths",
        ),
        ("sub", "not a regular file"),
        ("missing.bin", "cannot read 'missing.bin'"),
    ];
    for (uri, words) in refused {
        let path = gltf_with_uri(&dir, "bad.gltf", uri, 36);
        let m = load_within(&path, 10).unwrap_err().to_string();
        assert!(m.contains("bad.gltf") && m.contains(words), "{uri}: {m}");
        assert!(!m.contains("4321"), "the size of a file outside leaks: {m}");
    }
    let m = load_within(&gltf_with_uri(&dir, "short.gltf", "tri.bin", 100), 10)
        .unwrap_err()
        .to_string();
    assert!(m.contains("has 36 bytes, its byteLength says 100"), "{m}");
    // A byteLength far past the file is refused from its size, before anything is read.
    let m = load_within(&gltf_with_uri(&dir, "huge.gltf", "tri.bin", 1 << 40), 10)
        .unwrap_err()
        .to_string();
    assert!(m.contains("its byteLength says 1099511627776"), "{m}");
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&secret, dir.join("link.bin")).unwrap();
        let m = load_within(&gltf_with_uri(&dir, "link.gltf", "link.bin", 36), 10)
            .unwrap_err()
            .to_string();
        assert!(m.contains("a link that leads outside"), "{m}");
        let fifo = dir.join("fifo.bin");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if made.is_ok_and(|s| s.success()) {
            let m = load_within(&gltf_with_uri(&dir, "fifo.gltf", "fifo.bin", 36), 10)
                .unwrap_err()
                .to_string();
            assert!(m.contains("'fifo.bin' is not a regular file"), "{m}");
            // The main file itself, too.
            let m = load_within(&fifo.with_file_name("fifo.bin"), 10);
            assert!(m.is_err());
        }
    }
}

#[test]
fn a_gltf_path_that_is_not_a_regular_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("looks.glb");
    std::fs::create_dir(&folder).unwrap();
    let m = load_gltf(&folder, 30.0).unwrap_err().to_string();
    assert!(
        m.contains("looks.glb") && m.contains("not a regular file"),
        "{m}"
    );
}

/// `meshes` meshes that all reuse one 4-vertex accessor and one offset accessor, each naming
/// its target differently: the merged mesh would hold meshes² × 12 values.
fn reused_accessors(meshes: usize) -> (Builder, Value) {
    let mut b = Builder::default();
    let quad = b.vec3(&QUAD);
    let indices = b.u16s(&[0, 1, 2, 0, 2, 3]);
    let offsets = b.vec3(&[[0.0, 0.0, 1.0]; 4]);
    let doc = json!({
        "scenes": [{"nodes": (0..meshes).collect::<Vec<_>>()}],
        "nodes": (0..meshes).map(|m| json!({"mesh": m})).collect::<Vec<_>>(),
        "meshes": (0..meshes).map(|m| json!({
            "extras": {"targetNames": [format!("t{m}")]},
            "primitives": [{"attributes": {"POSITION": quad}, "indices": indices,
                            "targets": [{"POSITION": offsets}]}]
        })).collect::<Vec<_>>()
    });
    (b, doc)
}

#[test]
fn accessors_reused_over_and_over_are_refused_before_memory_grows() {
    let dir = tempfile::tempdir().unwrap();
    let (b, doc) = reused_accessors(100);
    let mesh = load_gltf(&write_glb(dir.path(), &b, doc), 30.0)
        .unwrap()
        .mesh
        .unwrap();
    assert_eq!((mesh.vertex_count(), mesh.morph_targets.len()), (400, 100));
    // 3000 meshes: a file of ~0.4 MB whose merged mesh would hold 3000 × 12000 × 3 values
    // (430 MB); the budget is 2^25 values plus 16 per byte of the file.
    let (b, doc) = reused_accessors(3000);
    let path = write(
        dir.path(),
        "amplified.glb",
        &glb(&b.document(doc, None), &b.bin),
    );
    let size = std::fs::metadata(&path).unwrap().len();
    let m = load_gltf(&path, 30.0).unwrap_err().to_string();
    assert!(
        m.contains("amplified.glb") && m.contains("crafted file"),
        "{m}"
    );
    assert!(m.contains(&format!("a file of {size} bytes")), "{m}");
    let limit =
        faceret::io::gltf::BUDGET_FLOOR_VALUES + faceret::io::gltf::BUDGET_VALUES_PER_BYTE * size;
    assert!(
        m.contains(&format!("past {} million values", limit / 1_000_000)),
        "{m}"
    );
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
