//! Writer → reader round trips on random meshes.
//!
//! - OBJ: the library has no OBJ writer (the CLI's `--obj-seq` one is private), so the test
//!   writes the text itself, in every form the format allows and the reader takes (shortest or
//!   exponent coordinates, `v/vt/vn` and negative corners, polygons, `o`/`g`/`usemtl` parts,
//!   comments, CRLF), and the reader must give back the mesh it describes: the positions bit
//!   for bit, the polygons fan-split, the parts.
//! - glTF: `glb_bytes` (a mesh with morph targets, a weights animation and an exact per-frame
//!   animation) read back by `load_gltf`.

use std::path::Path;

use faceret::io::gltf::load_gltf;
use faceret::io::gltf_write::glb_bytes;
use faceret::io::obj::parse_obj;
use faceret::{Animation, AnimationData, Mesh, MorphTarget, Part};
use proptest::prelude::*;

fn coordinate() -> impl Strategy<Value = f32> {
    prop_oneof![
        (-1000i32..1000).prop_map(|c| c as f32 * 0.01),
        any::<f32>().prop_filter("finite", |x| x.is_finite()),
        Just(0.0f32),
        Just(-0.0f32),
        Just(f32::MIN_POSITIVE),
        Just(f32::MAX),
    ]
}

/// The (object, group, material) a polygon is written under.
type State = (String, String, Option<String>);

fn state() -> impl Strategy<Value = State> {
    (
        prop::sample::select(vec!["", "head", "eyes"]),
        prop::sample::select(vec!["", "face", "face lips"]),
        prop::option::of(prop::sample::select(vec!["skin", "eye"])),
    )
        .prop_map(|(o, g, m)| (o.to_string(), g.to_string(), m.map(str::to_string)))
}

#[derive(Debug, Clone)]
struct ObjCase {
    positions: Vec<[f32; 3]>,
    polygons: Vec<(Vec<u32>, State)>,
    exponent: bool,
    corner_form: u8,
    negative: bool,
    crlf: bool,
    comments: bool,
}

fn obj_case() -> impl Strategy<Value = ObjCase> {
    (3usize..30)
        .prop_flat_map(|n| {
            let positions = prop::collection::vec([coordinate(), coordinate(), coordinate()], n);
            let polygon = (prop::collection::vec(0..n as u32, 3..7), state());
            let polygons = prop::collection::vec(polygon, 1..25);
            let style = (
                any::<bool>(),
                0u8..4,
                any::<bool>(),
                any::<bool>(),
                any::<bool>(),
            );
            (positions, polygons, style)
        })
        .prop_map(
            |(positions, polygons, (exponent, corner_form, negative, crlf, comments))| ObjCase {
                positions,
                polygons,
                exponent,
                corner_form,
                negative,
                crlf,
                comments,
            },
        )
}

fn obj_text(c: &ObjCase) -> String {
    let n = c.positions.len();
    let mut lines = vec!["# round trip".to_string(), "mtllib x.mtl".to_string()];
    for p in &c.positions {
        let line = if c.exponent {
            format!("v {:e} {:e} {:e}", p[0], p[1], p[2])
        } else {
            format!("v {} {} {}", p[0], p[1], p[2])
        };
        lines.push(if c.comments {
            format!("{line} # a vertex")
        } else {
            line
        });
    }
    lines.push("vt 0 0".into());
    lines.push("vn 0 0 1".into());
    let mut current: Option<&State> = None;
    for (corners, st) in &c.polygons {
        if current != Some(st) {
            lines.push(format!("o {}", st.0));
            lines.push(format!("g {}", st.1));
            lines.push(format!("usemtl {}", st.2.as_deref().unwrap_or("")));
            current = Some(st);
        }
        let corner = |i: u32| {
            let v = if c.negative {
                format!("-{}", n as u32 - i)
            } else {
                format!("{}", i + 1)
            };
            match c.corner_form {
                0 => v,
                1 => format!("{v}/1"),
                2 => format!("{v}//1"),
                _ => format!("{v}/1/1"),
            }
        };
        let words: Vec<String> = corners.iter().map(|&i| corner(i)).collect();
        lines.push(format!("f {}", words.join(" ")));
        if c.comments {
            lines.push("s off".into());
        }
    }
    let end = if c.crlf { "\r\n" } else { "\n" };
    lines.join(end) + end
}

/// The mesh an OBJ case describes: polygons fan-split, parts as runs of one state.
fn expected_mesh(c: &ObjCase) -> Mesh {
    let mut mesh = Mesh {
        positions: c.positions.clone(),
        ..Default::default()
    };
    let mut open: Option<&State> = None;
    for (corners, st) in &c.polygons {
        if open != Some(st) {
            let name = if st.0.is_empty() && st.1.is_empty() {
                String::new()
            } else {
                format!("{}/{}", st.0, st.1)
            };
            mesh.parts.push(Part {
                name,
                material: st.2.clone(),
                first_triangle: mesh.triangles.len(),
                triangle_count: 0,
                gltf: None,
            });
            open = Some(st);
        }
        for i in 1..corners.len() - 1 {
            mesh.triangles
                .push([corners[0], corners[i], corners[i + 1]]);
        }
        mesh.parts.last_mut().unwrap().triangle_count += corners.len() - 2;
    }
    mesh
}

#[derive(Debug, Clone)]
struct GltfCase {
    mesh: Mesh,
    fps: f32,
    weights: Vec<f32>,
    frames: Vec<[f32; 3]>,
}

fn gltf_case() -> impl Strategy<Value = GltfCase> {
    (
        3usize..25,
        0usize..4,
        1usize..6,
        prop::sample::select(vec![24.0f32, 30.0, 60.0]),
    )
        .prop_flat_map(|(n, targets, frames, fps)| {
            let small = || (-500i32..500).prop_map(|c| c as f32 * 0.002);
            let positions = prop::collection::vec([small(), small(), small()], n);
            let triangles = prop::collection::vec([0..n as u32, 0..n as u32, 0..n as u32], 1..30);
            let deltas = prop::collection::vec(
                prop::collection::vec([small(), small(), small()], n),
                targets,
            );
            let weights = prop::collection::vec(0i32..=100, frames * targets)
                .prop_map(|w| w.into_iter().map(|x| x as f32 * 0.01).collect::<Vec<f32>>());
            let shapes = prop::collection::vec([small(), small(), small()], frames * n);
            (positions, triangles, deltas, weights, shapes, Just(fps))
        })
        .prop_map(|(positions, triangles, deltas, weights, shapes, fps)| {
            let morph_targets = deltas
                .into_iter()
                .enumerate()
                .map(|(k, deltas)| MorphTarget {
                    name: format!("shape{k}"),
                    deltas,
                })
                .collect();
            let mesh = Mesh {
                positions,
                triangles,
                parts: Vec::new(),
                morph_targets,
            };
            GltfCase {
                mesh,
                fps,
                weights,
                frames: shapes,
            }
        })
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-5 * (1.0 + a.abs().max(b.abs()))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn obj_text_reads_back_as_the_mesh_it_describes(c in obj_case()) {
        let text = obj_text(&c);
        let mesh = parse_obj(&text, Path::new("round.obj")).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let want = expected_mesh(&c);
        // bit for bit: -0.0 stays -0.0, f32::MAX stays finite
        let bits = |m: &Mesh| m.positions.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
        prop_assert_eq!(bits(&mesh), bits(&want));
        prop_assert_eq!(&mesh.triangles, &want.triangles);
        prop_assert_eq!(&mesh.parts, &want.parts);
    }

    #[test]
    fn glb_reads_back_as_written(c in gltf_case()) {
        let mut animations = Vec::new();
        let names: Vec<String> = c.mesh.morph_targets.iter().map(|t| t.name.clone()).collect();
        if !names.is_empty() {
            animations.push(Animation {
                name: "talk".into(),
                fps: c.fps,
                data: AnimationData::Weights { names: names.clone(), values: c.weights.clone() },
            });
        }
        animations.push(Animation {
            name: "exact".into(),
            fps: c.fps,
            data: AnimationData::Shapes { vertex_count: c.mesh.vertex_count(), positions: c.frames.clone() },
        });
        let bytes = glb_bytes(&c.mesh, &animations).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("round.glb");
        std::fs::write(&path, &bytes).unwrap();
        let scene = load_gltf(&path, c.fps).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let back = scene.mesh.expect("a mesh");
        prop_assert_eq!(&back.positions, &c.mesh.positions);
        prop_assert_eq!(&back.triangles, &c.mesh.triangles);
        prop_assert_eq!(&back.morph_targets[..names.len()], &c.mesh.morph_targets[..]);
        let frames = c.frames.len() / c.mesh.vertex_count();
        if !names.is_empty() {
            let talk = scene.animations.iter().find(|a| a.name == "talk").expect("talk");
            prop_assert_eq!(talk.frame_count(), frames);
            let AnimationData::Weights { names: got_names, .. } = &talk.data else {
                return Err(TestCaseError::fail("weights expected"));
            };
            let binding = faceret::names::bind_curves(got_names, &back).unwrap();
            for f in 0..frames {
                let w = binding.rig_weights(talk.frame_weights(f).unwrap());
                let want = &c.weights[f * names.len()..(f + 1) * names.len()];
                for (k, x) in want.iter().enumerate() {
                    prop_assert!(close(w[k], *x), "frame {} weight {}: {} vs {}", f, k, w[k], x);
                }
            }
        }
        let exact = scene.animations.iter().find(|a| a.name == "exact").expect("exact");
        prop_assert_eq!(exact.frame_count(), frames);
        let (mut got, mut want) = (Vec::new(), Vec::new());
        for f in 0..frames {
            exact.frame_shape(&back, f, &mut got).unwrap();
            animations.last().unwrap().frame_shape(&c.mesh, f, &mut want).unwrap();
            for (g, w) in got.iter().zip(&want) {
                for k in 0..3 {
                    prop_assert!(close(g[k], w[k]), "frame {}: {:?} vs {:?}", f, g, w);
                }
            }
        }
    }
}
