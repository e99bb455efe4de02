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
