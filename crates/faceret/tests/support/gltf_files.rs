//! Small glTF files built by hand for the reader's tests: a binary buffer with its views and
//! accessors ([`Builder`]), the GLB container, data URIs, and a rich two-mesh scene.

#![allow(dead_code)] // each includer uses some of it

use std::path::{Path, PathBuf};

use faceret::io::Scene;
use faceret::AnimationData;
use serde_json::{json, Value};

/// Accumulates a binary buffer with its buffer views and accessors.
#[derive(Default)]
pub struct Builder {
    pub bin: Vec<u8>,
    pub views: Vec<Value>,
    pub accessors: Vec<Value>,
}

impl Builder {
    pub fn view(&mut self, bytes: &[u8]) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        self.views.push(json!({
            "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()
        }));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    pub fn accessor(&mut self, accessor: Value) -> usize {
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    pub fn floats(&mut self, data: &[f32], ty: &str) -> usize {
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

    pub fn vec3(&mut self, data: &[[f32; 3]]) -> usize {
        self.floats(&data.concat(), "VEC3")
    }

    pub fn u16s(&mut self, data: &[u16]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|i| i.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.accessor(json!({
            "bufferView": view, "componentType": 5123, "count": data.len(), "type": "SCALAR"
        }))
    }

    /// A VEC3 accessor of `count` zeros (no buffer view) with sparse replacements.
    pub fn sparse_vec3(&mut self, count: usize, indices: &[u16], values: &[[f32; 3]]) -> usize {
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
    pub fn document(&self, mut doc: Value, uri: Option<String>) -> Value {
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

pub fn glb(doc: &Value, bin: &[u8]) -> Vec<u8> {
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

pub fn base64(bytes: &[u8]) -> String {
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

pub const QUAD: [[f32; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
];

/// Two meshes under three nodes, with merged morph targets and four animations.
pub fn rich_scene() -> (Builder, Value) {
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

pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

pub fn write_glb(dir: &Path, b: &Builder, doc: Value) -> PathBuf {
    write(dir, "scene.glb", &glb(&b.document(doc, None), &b.bin))
}

pub fn close(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
}

pub fn weights(scene: &Scene, index: usize) -> (&[String], &[f32], usize) {
    let a = &scene.animations[index];
    let AnimationData::Weights { names, values } = &a.data else {
        panic!("weights expected");
    };
    (names, values, a.frame_count())
}
