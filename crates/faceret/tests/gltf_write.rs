//! The GLB writer: round trips through the `gltf` crate and through faceret's own reader, and
//! the Khronos glTF validator (tests/validate_gltf.mjs, installed with `cd tests && npm ci`).

use std::path::{Path, PathBuf};
use std::process::Command;

use faceret::io::gltf::load_gltf;
use faceret::io::gltf_write::{glb_bytes, write_glb};
use faceret::{Animation, AnimationData, Mesh, MorphTarget};
use gltf::animation::util::ReadOutputs;
use gltf::animation::Interpolation;
use serde_json::Value;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A bumpy 5×4 grid (20 vertices, 24 triangles) with two ICT-style morph targets.
fn face() -> Mesh {
    let (w, h) = (5u32, 4u32);
    let mut positions = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f32 * 0.25, y as f32 * 0.3);
            positions.push([fx, fy, 0.1 * (fx * 3.0).sin() * (fy * 2.0).cos()]);
        }
    }
    let mut triangles = Vec::new();
    for y in 0..h - 1 {
        for x in 0..w - 1 {
            let i = y * w + x;
            triangles.push([i, i + 1, i + w + 1]);
            triangles.push([i, i + w + 1, i + w]);
        }
    }
    let n = positions.len();
    let jaw = (0..n)
        .map(|v| [0.0, if v < 10 { -0.2 } else { 0.0 }, 0.01 * v as f32])
        .collect();
    let blink = (0..n)
        .map(|v| [0.003 * v as f32, if v >= 15 { -0.05 } else { 0.0 }, 0.0])
        .collect();
    Mesh {
        positions,
        triangles,
        parts: Vec::new(),
        morph_targets: vec![
            MorphTarget {
                name: "eyeBlink_L".into(),
                deltas: blink,
            },
            MorphTarget {
                name: "jawOpen".into(),
                deltas: jaw,
            },
        ],
    }
}

const CURVES: [&str; 3] = ["JawOpen", "TongueOut", "EyeBlinkLeft"];
const WEIGHT_FRAMES: usize = 7;
const SHAPE_FRAMES: usize = 5;

/// ARKit-named curves in another order than the mesh targets, one matching none (`TongueOut`).
fn weights_animation() -> Animation {
    let mut values = Vec::new();
    for f in 0..WEIGHT_FRAMES {
        let t = f as f32 / (WEIGHT_FRAMES - 1) as f32;
        values.extend([t, 0.5, (t * 3.0).sin().abs() * 0.8 - 0.1]);
    }
    Animation {
        name: "talk".into(),
        fps: 30.0,
        data: AnimationData::Weights {
            names: CURVES.iter().map(|s| s.to_string()).collect(),
            values,
        },
    }
}

/// The rig's weights for frame `f` of [`weights_animation`], in mesh target order.
fn expected_rig_weights(f: usize) -> [f32; 2] {
    let v = weights_animation().frame_weights(f).unwrap().to_vec();
    [v[2], v[0]]
}

fn shapes_animation(mesh: &Mesh) -> Animation {
    let mut positions = Vec::new();
    for f in 0..SHAPE_FRAMES {
        for (v, p) in mesh.positions.iter().enumerate() {
            let s = f as f32 * 0.1;
            positions.push([
                p[0] + s * (v as f32 * 0.7).sin(),
                p[1] - 0.05 * s,
                p[2] + s * s * (v % 3) as f32,
            ]);
        }
    }
    Animation {
        name: "exact".into(),
        fps: 24.0,
        data: AnimationData::Shapes {
            vertex_count: mesh.vertex_count(),
            positions,
        },
    }
}

fn scene() -> (Mesh, Vec<Animation>) {
    let mesh = face();
    let animations = vec![weights_animation(), shapes_animation(&mesh)];
    (mesh, animations)
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn round_trip_through_the_gltf_crate() {
    let (mesh, animations) = scene();
    let bytes = glb_bytes(&mesh, &animations).unwrap();
    let (doc, buffers, _) = gltf::import_slice(&bytes).expect("gltf crate reads the GLB");
    assert_eq!(doc.as_json().asset.generator.as_deref(), Some("faceret"));
    assert_eq!(doc.scenes().count(), 1);
    assert_eq!(doc.nodes().count(), 1);
    let gmesh = doc.meshes().next().unwrap();
    assert_eq!(doc.meshes().count(), 1);
    assert_eq!(gmesh.primitives().count(), 1);
    let prim = gmesh.primitives().next().unwrap();
    let reader = prim.reader(|b| Some(&buffers[b.index()]));

    let positions: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    assert_eq!(positions, mesh.positions);
    let indices: Vec<u32> = match reader.read_indices().unwrap() {
        gltf::mesh::util::ReadIndices::U32(it) => it.collect(),
        other => panic!("indices are not u32: {other:?}"),
    };
    let triangles: Vec<[u32; 3]> = indices.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    assert_eq!(triangles, mesh.triangles);
    let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
    assert_eq!(normals.len(), mesh.vertex_count());
    for n in &normals {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-6, "{n:?}");
        assert!(n[2] > 0.5, "the grid faces +Z: {n:?}");
    }

    // Targets: the mesh's, then one per frame of the shapes animation.
    let names: Vec<String> = serde_json::from_str(gmesh.extras().as_ref().unwrap().get())
        .map(|v: Value| serde_json::from_value(v["targetNames"].clone()).unwrap())
        .unwrap();
    let mut expected_names = vec!["eyeBlink_L".to_string(), "jawOpen".to_string()];
    expected_names.extend((0..SHAPE_FRAMES).map(|f| format!("frame{f}")));
    assert_eq!(names, expected_names);
    assert_eq!(gmesh.weights(), Some(&vec![0.0; names.len()][..]));
    let targets: Vec<Vec<[f32; 3]>> = reader
        .read_morph_targets()
        .map(|(p, _, _)| p.unwrap().collect())
        .collect();
    assert_eq!(targets.len(), names.len());
    assert_eq!(targets[0], mesh.morph_targets[0].deltas);
    assert_eq!(targets[1], mesh.morph_targets[1].deltas);
    let AnimationData::Shapes {
        positions: frames, ..
    } = &animations[1].data
    else {
        unreachable!()
    };
    let n = mesh.vertex_count();
    for f in 0..SHAPE_FRAMES {
        for v in 0..n {
            let got = targets[2 + f][v];
            let want = frames[f * n + v];
            for k in 0..3 {
                assert!(close(mesh.positions[v][k] + got[k], want[k], 1e-6));
            }
        }
    }

    // Animations: one weights channel each, a key per frame, a weight per target per key.
    let anims: Vec<gltf::Animation> = doc.animations().collect();
    assert_eq!(anims.len(), 2);
    let expect = [
        ("talk", WEIGHT_FRAMES, 30.0f32, Interpolation::Linear),
        ("exact", SHAPE_FRAMES, 24.0, Interpolation::Step),
    ];
    for (anim, (name, frames, fps, interpolation)) in anims.iter().zip(expect) {
        assert_eq!(anim.name(), Some(name));
        assert_eq!(anim.channels().count(), 1);
        let channel = anim.channels().next().unwrap();
        assert_eq!(channel.target().node().index(), 0);
        assert_eq!(channel.sampler().interpolation(), interpolation);
        let r = channel.reader(|b| Some(&buffers[b.index()]));
        let times: Vec<f32> = r.read_inputs().unwrap().collect();
        assert_eq!(times.len(), frames);
        for (f, t) in times.iter().enumerate() {
            assert_eq!(*t, f as f32 / fps);
        }
        let Some(ReadOutputs::MorphTargetWeights(w)) = r.read_outputs() else {
            panic!("not a weights channel")
        };
        let w: Vec<f32> = w.into_f32().collect();
        assert_eq!(w.len(), frames * names.len());
        for (f, row) in w.chunks(names.len()).enumerate() {
            if interpolation == Interpolation::Linear {
                assert_eq!(row[..2], expected_rig_weights(f));
                assert!(row[2..].iter().all(|&x| x == 0.0));
            } else {
                let mut one_hot = vec![0.0; names.len()];
                one_hot[2 + f] = 1.0;
                assert_eq!(row, one_hot);
            }
        }
    }
}

#[test]
fn round_trip_through_faceret_reader() {
    let (mesh, animations) = scene();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("face.glb");
    write_glb(&path, &mesh, &animations).unwrap();

    // Weights, sampled back at their own rate.
    let scene = load_gltf(&path, 30.0).unwrap();
    let back = scene.mesh.unwrap();
    assert_eq!(back.positions, mesh.positions);
    assert_eq!(back.triangles, mesh.triangles);
    assert_eq!(back.morph_targets[..2], mesh.morph_targets[..]);
    assert_eq!(back.morph_targets.len(), 2 + SHAPE_FRAMES);
    let talk = scene.animations.iter().find(|a| a.name == "talk").unwrap();
    assert_eq!(talk.frame_count(), WEIGHT_FRAMES);
    let AnimationData::Weights { names, .. } = &talk.data else {
        panic!("weights expected")
    };
    let binding = faceret::names::bind_curves(names, &back).unwrap();
    for f in 0..WEIGHT_FRAMES {
        let w = binding.rig_weights(talk.frame_weights(f).unwrap());
        let want = expected_rig_weights(f);
        assert!(
            (w[0] - want[0]).abs() <= 1e-6,
            "frame {f}: {w:?} vs {want:?}"
        );
        assert!(
            (w[1] - want[1]).abs() <= 1e-6,
            "frame {f}: {w:?} vs {want:?}"
        );
        assert!(w[2..].iter().all(|&x| x == 0.0), "frame {f}: {w:?}");
    }

    // The exact form: every frame's positions, sampled back at the shapes animation's rate.
    let scene = load_gltf(&path, 24.0).unwrap();
    let back = scene.mesh.unwrap();
    let exact = scene.animations.iter().find(|a| a.name == "exact").unwrap();
    assert_eq!(exact.frame_count(), SHAPE_FRAMES);
    let (mut got, mut want) = (Vec::new(), Vec::new());
    for f in 0..SHAPE_FRAMES {
        exact.frame_shape(&back, f, &mut got).unwrap();
        animations[1].frame_shape(&mesh, f, &mut want).unwrap();
        for (g, w) in got.iter().zip(&want) {
            for k in 0..3 {
                assert!(close(g[k], w[k], 1e-6), "frame {f}: {g:?} vs {w:?}");
            }
        }
    }
}

#[test]
fn write_glb_replaces_files_and_reports_bad_paths() {
    let (mesh, animations) = scene();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.glb");
    std::fs::write(&path, b"old").unwrap();
    write_glb(&path, &mesh, &animations).unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        glb_bytes(&mesh, &animations).unwrap()
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(leftovers.len(), 1, "{leftovers:?}");

    let missing = dir.path().join("no/such/dir/out.glb");
    let err = write_glb(&missing, &mesh, &[]).unwrap_err();
    assert!(err.to_string().contains("out.glb"), "{err}");

    // Bad input names the file and leaves the old one alone.
    let mut bad = weights_animation();
    bad.fps = -1.0;
    let err = write_glb(&path, &mesh, &[bad]).unwrap_err();
    assert!(err.to_string().contains("out.glb"), "{err}");
    assert!(gltf::Gltf::open(&path).is_ok());
}

/// Runs tests/validate_gltf.mjs on `file`; returns its JSON summary.
fn validate(file: &Path) -> Value {
    let script = repo_root().join("tests/validate_gltf.mjs");
    let out = Command::new("node")
        .arg(&script)
        .arg(file)
        .output()
        .unwrap_or_else(|e| panic!("cannot run node (needed for the glTF validator): {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let report: Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!(
            "validator output is not JSON ({e}): {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    println!("{}: {report:#}", file.display());
    report
}

#[test]
fn khronos_validator_accepts_the_output() {
    if !repo_root()
        .join("tests/node_modules/gltf-validator")
        .exists()
    {
        let note = "the Khronos glTF validator is not installed (cd tests && npm ci)";
        if std::env::var("FACERET_REQUIRE_VALIDATOR").as_deref() == Ok("1") {
            panic!("{note}, and FACERET_REQUIRE_VALIDATOR=1");
        }
        eprintln!("note: skipping: {note}");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (mesh, animations) = scene();

    // Morph targets with both kinds of animation; then the smallest case: one frame of each.
    let full = dir.path().join("full.glb");
    write_glb(&full, &mesh, &animations).unwrap();
    let mut one_frame = vec![weights_animation(), shapes_animation(&mesh)];
    if let AnimationData::Weights { values, .. } = &mut one_frame[0].data {
        values.truncate(CURVES.len());
    }
    if let AnimationData::Shapes { positions, .. } = &mut one_frame[1].data {
        positions.truncate(mesh.vertex_count());
    }
    let small = dir.path().join("one_frame.glb");
    write_glb(&small, &mesh, &one_frame).unwrap();
    // And a plain mesh: no targets, no animation.
    let plain_mesh = Mesh {
        morph_targets: Vec::new(),
        ..mesh.clone()
    };
    let plain = dir.path().join("plain.glb");
    write_glb(&plain, &plain_mesh, &[]).unwrap();

    for file in [&full, &small, &plain] {
        let report = validate(file);
        assert_eq!(report["numErrors"], 0, "{}: {report:#}", file.display());
        assert_eq!(report["numWarnings"], 0, "{}: {report:#}", file.display());
    }
}

/// Every morph target carries `NORMAL` offsets: by default the smooth normals of
/// `rest + target` minus the rest normals (exact for the exact form's frames), or the given ones.
#[test]
fn morph_targets_carry_normal_offsets() {
    use faceret::io::gltf_write::{glb_bytes_with, vertex_normals, TargetNormals};
    let (mesh, animations) = scene();
    let bytes = glb_bytes(&mesh, &animations).unwrap();
    let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let rest: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
    type Offsets = Vec<[f32; 3]>;
    let targets: Vec<(Offsets, Offsets)> = reader
        .read_morph_targets()
        .map(|(p, n, _)| (p.unwrap().collect(), n.expect("NORMAL offsets").collect()))
        .collect();
    assert_eq!(targets.len(), 2 + SHAPE_FRAMES);
    for (t, (deltas, normals)) in targets.iter().enumerate() {
        let moved: Vec<[f32; 3]> = mesh
            .positions
            .iter()
            .zip(deltas)
            .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]])
            .collect();
        let truth = vertex_normals(&moved, &mesh.triangles);
        for ((r, n), w) in rest.iter().zip(normals).zip(&truth) {
            for k in 0..3 {
                assert!((r[k] + n[k] - w[k]).abs() < 1e-5, "target {t}");
            }
        }
    }
    // Given offsets are written as given; a wrong count is an error.
    let given = vec![vec![[0.0, 0.5, 0.0]; mesh.vertex_count()]; 2];
    let bytes = glb_bytes_with(&mesh, &[], TargetNormals::Given(&given)).unwrap();
    let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    for (_, n, _) in reader.read_morph_targets() {
        assert!(n.unwrap().all(|v| v == [0.0, 0.5, 0.0]));
    }
    assert!(glb_bytes_with(&mesh, &[], TargetNormals::Given(&given[..1])).is_err());
}
