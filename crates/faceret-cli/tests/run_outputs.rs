//! What `faceret run` refuses to write, and the choices it makes about its outputs, on the
//! engine_tiny fixture bundle: never over a file the run reads (bundle files, input frames,
//! curves, rigs, the avatar), only over regular files, names up to the file-name limit, no
//! non-finite frame in any output, the exact form's limit, the curve binding report, the
//! default form, B's rig from another file, and the avatar's face.

use std::path::{Path, PathBuf};
use std::process::Command;

use faceret::io::gltf::load_gltf;
use faceret::io::gltf_write::write_glb;
use faceret::AnimationData;

mod common;
use common::{bundle_copy, engine_tiny, faceret, failed, mesh, ok, repo};

/// An OBJ sequence of A's rest shape, `frames` frames; `huge` puts a vertex at 3e38 in one
/// frame (finite, but the model overflows on it).
fn obj_frames(dir: &Path, name: &str, frames: usize, huge: Option<usize>) -> PathBuf {
    let a = mesh(&engine_tiny().join("a_rest.glb"));
    let out = dir.join(name);
    std::fs::create_dir_all(&out).unwrap();
    for f in 0..frames {
        let mut text = String::new();
        for (v, p) in a.positions.iter().enumerate() {
            let x = if huge == Some(f) && v == 0 {
                3e38
            } else {
                p[0]
            };
            text += &format!("v {x} {} {}\n", p[1] + 0.01 * f as f32, p[2]);
        }
        for t in &a.triangles {
            text += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        std::fs::write(out.join(format!("frame_{f}.obj")), text).unwrap();
    }
    out
}

fn digest(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap()
}

#[test]
fn outputs_never_replace_what_the_run_reads() {
    let dir = tempfile::tempdir().unwrap();
    let bundle = bundle_copy(dir.path());
    let frames = obj_frames(dir.path(), "frames", 3, None);
    let b = bundle.to_str().unwrap();
    for member in [
        "model.onnx",
        "faceret.json",
        "a_landmarks.json",
        "b_rest.glb",
    ] {
        let target = bundle.join(member);
        let before = digest(&target);
        let e = failed(&faceret(&[
            "run",
            frames.to_str().unwrap(),
            "--model",
            b,
            "-o",
            target.to_str().unwrap(),
        ]));
        assert!(
            e.contains(&format!("the bundle's {member}")) && e.contains("which this run reads"),
            "{e}"
        );
        assert_eq!(digest(&target), before, "{member} was changed");
    }
    // An input frame of an OBJ sequence, as -o, --curves-out or inside --obj-seq.
    let frame0 = frames.join("frame_0.obj");
    let before = digest(&frame0);
    let e = failed(&faceret(&[
        "run",
        frames.to_str().unwrap(),
        "--model",
        b,
        "-o",
        frame0.to_str().unwrap(),
    ]));
    assert!(
        e.contains("the input frame") && e.contains("frame_0.obj"),
        "{e}"
    );
    let e = failed(&faceret(&[
        "run",
        frames.to_str().unwrap(),
        "--model",
        b,
        "--curves-out",
        frame0.to_str().unwrap(),
    ]));
    assert!(e.contains("which this run reads"), "{e}");
    let e = failed(&faceret(&[
        "run",
        frames.to_str().unwrap(),
        "--model",
        b,
        "--obj-seq",
        frames.to_str().unwrap(),
    ]));
    assert!(e.contains("is the input"), "{e}");
    assert_eq!(digest(&frame0), before);
    // The same file for two outputs.
    let out = dir.path().join("x.glb");
    let e = failed(&faceret(&[
        "run",
        frames.to_str().unwrap(),
        "--model",
        b,
        "-o",
        out.to_str().unwrap(),
        "--curves-out",
        out.to_str().unwrap(),
    ]));
    assert!(e.contains("also the output GLB"), "{e}");
    // A relative path to an input through another folder is still the input.
    let sneaky = bundle.join("../bundle/./model.onnx");
    let e = failed(&faceret(&[
        "run",
        frames.to_str().unwrap(),
        "--model",
        b,
        "-o",
        sneaky.to_str().unwrap(),
    ]));
    assert!(e.contains("the bundle's model.onnx"), "{e}");
}

#[cfg(unix)]
#[test]
fn only_regular_files_are_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let frames = obj_frames(dir.path(), "frames", 2, None);
    let f = engine_tiny();
    let run = |out: &Path| {
        faceret(&[
            "run",
            frames.to_str().unwrap(),
            "--model",
            f.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
    };
    // A symlink (like /dev/stdout) stays a symlink and its target is untouched.
    let real = dir.path().join("real.txt");
    std::fs::write(&real, "keep").unwrap();
    let link = dir.path().join("link.glb");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let e = failed(&run(&link));
    assert!(
        e.contains("symbolic link") && e.contains("not a regular file"),
        "{e}"
    );
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read_to_string(&real).unwrap(), "keep");
    // A FIFO (a device node behaves the same; /dev/null is not tried here).
    let fifo = dir.path().join("fifo.glb");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let e = failed(&run(&fifo));
    assert!(e.contains("device, FIFO or socket"), "{e}");
    assert!(!std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_file());
    // A folder.
    let e = failed(&run(&frames.join("..")));
    assert!(
        e.contains("not a file path") || e.contains("a folder"),
        "{e}"
    );
    // A regular file is replaced, and names at the file-name limit work (no long temporary).
    let long = dir.path().join(format!("{}.glb", "x".repeat(251)));
    std::fs::write(&long, b"old").unwrap();
    ok(&run(&long));
    assert!(load_gltf(&long, 30.0).is_ok());
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(
        !left.iter().any(|n| n.to_string_lossy().ends_with(".tmp")),
        "{left:?}"
    );
}

/// ONNX Runtime turns the fixture's output into NaN for a coordinate of 3e38 (the native
/// backend, the default, keeps it finite), so these runs ask for ort.
#[test]
fn a_frame_the_model_breaks_on_is_refused_in_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let frames = obj_frames(dir.path(), "frames", 4, Some(2));
    let f = engine_tiny();
    let objs = dir.path().join("objs");
    let e = failed(&faceret(&[
        "run",
        frames.to_str().unwrap(),
        "--model",
        f.to_str().unwrap(),
        "--backend",
        "ort",
        "--obj-seq",
        objs.to_str().unwrap(),
    ]));
    assert!(
        e.contains("retargeted frame 2") && e.contains("non-finite"),
        "{e}"
    );
    for entry in std::fs::read_dir(&objs).unwrap() {
        let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        assert!(
            !text.contains("NaN") && !text.contains("inf"),
            "a non-finite frame was written"
        );
    }
    assert!(!objs.join("frame_00002.obj").exists());
    for form in ["--rig", "--compact", "--exact"] {
        let out = dir.path().join("x.glb");
        let e = failed(&faceret(&[
            "run",
            frames.to_str().unwrap(),
            "--model",
            f.to_str().unwrap(),
            "--backend",
            "ort",
            "-o",
            out.to_str().unwrap(),
            form,
        ]));
        assert!(e.contains("non-finite"), "{form}: {e}");
        assert!(!out.exists(), "{form}");
    }
}

/// A Live Link Face CSV of `frames` frames at 30 fps with JawOpen moving and two curves the
/// fixture's rig does not have.
fn csv(dir: &Path, frames: usize) -> PathBuf {
    let mut text =
        String::from("Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft,TongueOut,CheekPuff\n");
    for f in 0..frames {
        let (s, fr) = (f / 30, (f % 30) * 2);
        text += &format!(
            "00:00:{:02}:{fr:02}.000,4,{},0.3,0.2,0.1\n",
            s % 60,
            (f % 13) as f32 / 13.0
        );
    }
    let path = dir.join(format!("take{frames}.csv"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn curves_say_what_they_drive_and_strict_refuses_unbound_ones() {
    let dir = tempfile::tempdir().unwrap();
    let take = csv(dir.path(), 12);
    let rig = engine_tiny().join("a_rest.glb");
    let f = engine_tiny();
    let out = dir.path().join("o.glb");
    let text = ok(&faceret(&[
        "run",
        rig.to_str().unwrap(),
        "--curves",
        take.to_str().unwrap(),
        "--model",
        f.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]));
    assert!(
        text.contains("curves: 2 of 4 drive the rig's morph targets"),
        "{text}"
    );
    assert!(
        text.contains("JawOpen → jawOpen") && text.contains("EyeBlinkLeft → eyeBlink_L"),
        "{text}"
    );
    assert!(
        text.contains("unbound (2, ignored): TongueOut, CheekPuff"),
        "{text}"
    );
    let e = failed(&faceret(&[
        "run",
        rig.to_str().unwrap(),
        "--curves",
        take.to_str().unwrap(),
        "--model",
        f.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--strict",
    ]));
    assert!(
        e.contains("--strict: 2 curve(s) drive no morph target") && e.contains("TongueOut"),
        "{e}"
    );
}

#[test]
fn the_exact_form_refuses_long_takes_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let take = csv(dir.path(), 1001);
    let rig = engine_tiny().join("a_rest.glb");
    let f = engine_tiny();
    let out = dir.path().join("o.glb");
    let e = failed(&faceret(&[
        "run",
        rig.to_str().unwrap(),
        "--curves",
        take.to_str().unwrap(),
        "--model",
        f.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--exact",
    ]));
    assert!(
        e.contains("1001 frames")
            && e.contains("limited to 1000 frames")
            && e.contains("--compact"),
        "{e}"
    );
    assert!(!out.exists());
    // The default form takes it.
    let text = ok(&faceret(&[
        "run",
        rig.to_str().unwrap(),
        "--curves",
        take.to_str().unwrap(),
        "--model",
        f.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]));
    assert!(text.contains("retargeted 1001 frames"), "{text}");
    assert!(
        std::fs::metadata(&out).unwrap().len() < 200_000,
        "bounded by targets, not frames²"
    );
}

/// The fixture's target rest mesh in metres, moved, with or without its targets.
fn rig_in_metres(dir: &Path, targets: bool) -> PathBuf {
    let mut m = mesh(&engine_tiny().join("b_rest.glb"));
    for p in &mut m.positions {
        *p = [0.01 * p[0] + 0.3, 0.01 * p[1] + 1.6, 0.01 * p[2]];
    }
    for t in &mut m.morph_targets {
        for d in &mut t.deltas {
            *d = [0.01 * d[0], 0.01 * d[1], 0.01 * d[2]];
        }
    }
    if !targets {
        m.morph_targets.clear();
    }
    let path = dir.join(if targets { "rig_m.glb" } else { "plain_m.glb" });
    write_glb(&path, &m, &[]).unwrap();
    path
}

#[test]
fn b_rig_from_another_file_and_the_default_without_targets() {
    let dir = tempfile::tempdir().unwrap();
    let frames = obj_frames(dir.path(), "frames", 5, None);
    let f = engine_tiny();
    let (bundle_out, file_out) = (
        dir.path().join("bundle_rig.glb"),
        dir.path().join("file_rig.glb"),
    );
    let base = [
        "run",
        frames.to_str().unwrap(),
        "--model",
        f.to_str().unwrap(),
    ];
    let t1 = ok(&faceret(
        &[&base[..], &["-o", bundle_out.to_str().unwrap()]].concat(),
    ));
    let rig = rig_in_metres(dir.path(), true);
    let t2 = ok(&faceret(
        &[
            &base[..],
            &[
                "-o",
                file_out.to_str().unwrap(),
                "--target-rig",
                rig.to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    assert!(
        t2.contains("rig fit to --target-rig (2 morph targets)"),
        "{t2}"
    );
    // The same weights whichever space the rig is in; the file is the given rig.
    let weights = |p: &Path| match &load_gltf(p, 30.0).unwrap().animations[0].data {
        AnimationData::Weights { values, .. } => values.clone(),
        _ => panic!("weights"),
    };
    let (a, b) = (weights(&bundle_out), weights(&file_out));
    assert!(
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4),
        "{a:?} vs {b:?}"
    );
    assert!((mesh(&file_out).positions[0][1] - mesh(&rig).positions[0][1]).abs() < 1e-6);
    let residual = |t: &str| {
        t.lines()
            .find(|l| l.starts_with("rig fit"))
            .unwrap()
            .split("residual")
            .nth(1)
            .unwrap()
            .to_string()
    };
    assert_eq!(residual(&t1), residual(&t2));
    // B without morph targets: the compact form, said so; --rig is an error that says why.
    let plain = rig_in_metres(dir.path(), false);
    let out = dir.path().join("c.glb");
    let e = failed(&faceret(
        &[
            &base[..],
            &[
                "-o",
                out.to_str().unwrap(),
                "--target-rig",
                plain.to_str().unwrap(),
                "--rig",
            ],
        ]
        .concat(),
    ));
    assert!(
        e.contains("has no morph targets") && e.contains("--compact"),
        "{e}"
    );
    let text = ok(&faceret(
        &[
            &base[..],
            &[
                "-o",
                out.to_str().unwrap(),
                "--target-rig",
                plain.to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    assert!(
        text.contains("compact: ") && !text.contains("rig fit"),
        "{text}"
    );
    // Another shape with B's vertex count is refused.
    let mut other = mesh(&engine_tiny().join("b_rest.glb"));
    other.positions.reverse();
    let other_path = dir.path().join("other.glb");
    write_glb(&other_path, &other, &[]).unwrap();
    let e = failed(&faceret(
        &[
            &base[..],
            &[
                "-o",
                out.to_str().unwrap(),
                "--target-rig",
                other_path.to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    assert!(e.contains("not its shape"), "{e}");
}

#[test]
fn into_the_avatar_finds_its_face_and_keeps_everything() {
    let dir = tempfile::tempdir().unwrap();
    let frames = obj_frames(dir.path(), "frames", 6, None);
    let f = engine_tiny();
    let avatar_dir = dir.path().join("me");
    std::fs::create_dir_all(&avatar_dir).unwrap();
    for name in ["avatar.glb", "avatar.gltf", "avatar.bin", "avatar_skin.png"] {
        std::fs::copy(
            repo().join("tests/fixtures/avatar_tiny").join(name),
            avatar_dir.join(name),
        )
        .unwrap();
    }
    let avatar = avatar_dir.join("avatar.glb");
    let base = [
        "run",
        frames.to_str().unwrap(),
        "--model",
        f.to_str().unwrap(),
    ];
    // Default output: beside the avatar.
    let text = ok(&faceret(
        &[&base[..], &["--into", avatar.to_str().unwrap()]].concat(),
    ));
    let out = avatar_dir.join("avatar_animated.glb");
    assert!(
        text.contains("avatar_animated.glb") && out.is_file(),
        "{text}"
    );
    assert!(
        text.contains("drives 'Head' (2 targets), 'Teeth' (1 target), 'EyeLeft' (1 target)"),
        "{text}"
    );
    // Every node, mesh, skin, material, texture and animation of the input is still there, as
    // it was (the targets' lists aside); one animation more.
    let json = |p: &Path| -> serde_json::Value {
        let b = std::fs::read(p).unwrap();
        let n = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
        serde_json::from_slice(&b[20..20 + n]).unwrap()
    };
    let (before, after) = (json(&avatar), json(&out));
    for key in [
        "nodes",
        "skins",
        "materials",
        "textures",
        "samplers",
        "scenes",
        "extensionsUsed",
    ] {
        assert_eq!(before[key], after[key], "{key}");
    }
    assert_eq!(
        before["images"].as_array().unwrap().len(),
        after["images"].as_array().unwrap().len()
    );
    assert_eq!(before["meshes"].as_array().unwrap().len(), 5);
    for (m0, m1) in before["meshes"]
        .as_array()
        .unwrap()
        .iter()
        .zip(after["meshes"].as_array().unwrap())
    {
        assert_eq!(m0, m1, "--rig adds no morph targets");
    }
    let anims = after["animations"].as_array().unwrap();
    assert_eq!(anims.len(), 2);
    assert_eq!(anims[0], before["animations"][0]);
    // The avatar's idle animation still plays its joint.
    assert_eq!(anims[0]["channels"][0]["target"]["path"], "rotation");
    // The .gltf with its files gives the same avatar in one GLB (buffers and texture embedded).
    let out2 = dir.path().join("from_gltf.glb");
    ok(&faceret(
        &[
            &base[..],
            &[
                "--into",
                avatar_dir.join("avatar.gltf").to_str().unwrap(),
                "-o",
                out2.to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    let j2 = json(&out2);
    assert!(j2["images"][0].get("uri").is_none() && j2["images"][0]["mimeType"] == "image/png");
    assert!(j2["buffers"]
        .as_array()
        .unwrap()
        .iter()
        .all(|b| b.get("uri").is_none()));
    // Writing over the avatar's own files is refused.
    let e = failed(&faceret(
        &[
            &base[..],
            &[
                "--into",
                avatar_dir.join("avatar.gltf").to_str().unwrap(),
                "-o",
                avatar_dir.join("avatar.bin").to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    assert!(e.contains("the avatar's file"), "{e}");
    // --part picks by mesh or node name; a name that is not the face says what there is.
    ok(&faceret(
        &[
            &base[..],
            &[
                "--into",
                avatar.to_str().unwrap(),
                "--part",
                "HeadMesh",
                "-o",
                out2.to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    let e = failed(&faceret(
        &[
            &base[..],
            &[
                "--into",
                avatar.to_str().unwrap(),
                "--part",
                "Teeth",
                "-o",
                out2.to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    assert!(
        e.contains("no mesh named 'Teeth' has the bundle's target character's 375 vertices")
            && e.contains("Teeth (128 vertices)"),
        "{e}"
    );
    // An avatar without the bundle's face.
    let demo_avatar = dir.path().join("plain.glb");
    write_glb(&demo_avatar, &mesh(&engine_tiny().join("a_rest.glb")), &[]).unwrap();
    let e = failed(&faceret(
        &[
            &base[..],
            &[
                "--into",
                demo_avatar.to_str().unwrap(),
                "-o",
                out2.to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    assert!(
        e.contains("no mesh has the bundle's target character's 375 vertices")
            && e.contains("face (324 vertices)"),
        "{e}"
    );
    // The compact form adds its targets (with normals) to the face, after the face's own.
    let out3 = dir.path().join("compact.glb");
    let text = ok(&faceret(
        &[
            &base[..],
            &[
                "--into",
                avatar.to_str().unwrap(),
                "--compact",
                "--components",
                "2",
                "-o",
                out3.to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    assert!(text.contains("morph targets added to the face"), "{text}");
    let j3 = json(&out3);
    let head = &j3["meshes"][0];
    let names: Vec<&str> = head["extras"]["targetNames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(names[..2], ["jawOpen", "eyeBlinkLeft"]);
    assert_eq!(names[2], "faceret_offset");
    assert_eq!(head["weights"].as_array().unwrap().len(), names.len());
    assert_eq!(
        head["primitives"][0]["targets"].as_array().unwrap().len(),
        names.len()
    );
    assert!(head["primitives"][0]["targets"][3].get("NORMAL").is_some());
}
