//! Regression tests of issue 18 (hardening, second round) on the `faceret` command: `--into`
//! copies no file from outside the avatar, no output goes over the running program or its
//! ONNX Runtime library, `--batch`/`--threads` past their limits are one-line errors, and the
//! errors that misled (`--part`, a manifest's unit, `--exact` on a resampled take, a quadratic
//! curve report) say what is wrong. Where things are found is in locate.rs; the library's side
//! in crates/faceret/tests/hardening.rs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use faceret::{Animation, AnimationData};

mod common;
use common::{bundle_copy, engine_tiny, faceret, failed, ok, repo};

/// A Live Link Face take of `frames` frames on the fixture's A.
fn take(dir: &Path, frames: usize) -> PathBuf {
    let mut text = String::from("Timecode,BlendShapeCount,JawOpen\n");
    for f in 0..frames {
        text += &format!("00:00:00:{:02}.000,1,{}\n", 2 * f, f as f32 / frames as f32);
    }
    let path = dir.join("take.csv");
    std::fs::write(&path, text).unwrap();
    path
}

/// `run A --curves TAKE --model engine_tiny` plus `extra`.
fn run_take(dir: &Path, extra: &[&str]) -> Output {
    let rig = engine_tiny().join("a_rest.glb");
    let csv = take(dir, 4);
    let model = engine_tiny();
    let mut args = vec![
        "run",
        rig.to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    faceret(&args)
}

fn one_line(e: &str) -> &str {
    let lines: Vec<&str> = e.lines().filter(|l| !l.is_empty()).collect();
    assert_eq!(lines.len(), 1, "not one line: {e}");
    assert!(lines[0].starts_with("error: "), "{e}");
    lines[0]
}

/// Issue 18's reproduction: `"images": [{"uri": "/etc/passwd"}]` in the avatar, and
/// `grep root:x:0` matched the output GLB. Now the run is refused before anything is written.
#[test]
fn into_copies_nothing_from_outside_the_avatars_folder() {
    let dir = tempfile::tempdir().unwrap();
    let me = dir.path().join("me");
    std::fs::create_dir_all(&me).unwrap();
    for name in ["avatar.gltf", "avatar.bin", "avatar_skin.png"] {
        let from = repo().join("tests/fixtures/avatar_tiny").join(name);
        std::fs::copy(from, me.join(name)).unwrap();
    }
    let gltf = me.join("avatar.gltf");
    let original = std::fs::read_to_string(&gltf).unwrap();
    let out = dir.path().join("x.glb");
    let args = [
        "--into",
        gltf.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--backend",
        "native",
    ];
    // As it is, the avatar is animated.
    ok(&run_take(dir.path(), &args));
    std::fs::remove_file(&out).unwrap();
    for uri in [
        "/etc/passwd",
        "../../../../../../etc/passwd",
        "..%2Fsecret",
        "/proc/self/environ",
    ] {
        let text = original.replace(r#""uri": "avatar_skin.png""#, &format!(r#""uri": "{uri}""#));
        assert_ne!(text, original);
        std::fs::write(&gltf, text).unwrap();
        let e = failed(&run_take(dir.path(), &args));
        let line = one_line(&e);
        assert!(
            line.contains("avatar.gltf") && line.contains("image 0") && line.contains("outside"),
            "{uri}: {e}"
        );
        assert!(!out.exists(), "{uri}: an output was written");
    }
}

/// A hard link (or copy) of the program in `dir`, so a test that would replace it if the
/// guard failed replaces only the copy.
fn program_in(dir: &Path) -> PathBuf {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_faceret"));
    let copy = dir.join("faceret");
    if std::fs::hard_link(&exe, &copy).is_err() {
        std::fs::copy(&exe, &copy).unwrap();
    }
    copy
}

/// Issue 18: `run -o "$ORT_DYLIB_PATH"` replaced the ONNX Runtime library the run had loaded,
/// and `-o` the program itself replaced the `faceret` binary.
#[test]
fn outputs_never_replace_the_program_or_its_onnx_runtime() {
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let program = program_in(&bin);
    let before = std::fs::read(&program).unwrap();
    let rig = engine_tiny().join("a_rest.glb");
    let csv = take(dir.path(), 4);
    let model = engine_tiny();
    let run = |output: &Path, backend: &str, ort: Option<&Path>| {
        let mut cmd = Command::new(&program);
        cmd.args([
            "run",
            rig.to_str().unwrap(),
            "--curves",
            csv.to_str().unwrap(),
        ])
        .args(["--model", model.to_str().unwrap(), "--backend", backend])
        .arg("-o")
        .arg(output)
        .current_dir(dir.path());
        if let Some(lib) = ort {
            cmd.env("ORT_DYLIB_PATH", lib);
        }
        cmd.output().unwrap()
    };
    let e = failed(&run(&program, "native", None));
    assert!(one_line(&e).contains("the running program"), "{e}");
    assert_eq!(
        std::fs::read(&program).unwrap(),
        before,
        "the program was replaced"
    );

    let library = std::fs::read_dir(repo().join(".faceret/lib"))
        .ok()
        .and_then(|mut d| {
            d.find_map(|e| {
                let p = e.ok()?.path();
                let name = p.file_name()?.to_str()?.to_string();
                name.starts_with("libonnxruntime.so").then_some(p)
            })
        });
    let Some(library) = library else {
        eprintln!("SKIPPED the ONNX Runtime half: no .faceret/lib (run scripts/setup.sh)");
        return;
    };
    let lib = dir.path().join("lib/libonnxruntime.so");
    std::fs::create_dir_all(lib.parent().unwrap()).unwrap();
    if std::fs::hard_link(&library, &lib).is_err() {
        std::fs::copy(&library, &lib).unwrap();
    }
    let size = std::fs::metadata(&lib).unwrap().len();
    let e = failed(&run(&lib, "ort", Some(&lib)));
    assert!(one_line(&e).contains("the ONNX Runtime library"), "{e}");
    assert_eq!(
        std::fs::metadata(&lib).unwrap().len(),
        size,
        "the library was replaced"
    );
}

/// Issue 18: `--batch 100000000` aborted (exit 134, a 388 GB allocation and a backtrace);
/// `--threads 100000` crashed (139) or ran on; `--threads 5000` did not exit.
#[test]
fn batch_and_threads_past_their_limits_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.glb");
    for (flag, value) in [
        ("--batch", "100000000"),
        ("--threads", "100000"),
        ("--threads", "5000"),
    ] {
        for backend in ["native", "ort"] {
            let o = run_take(
                dir.path(),
                &[
                    flag,
                    value,
                    "--backend",
                    backend,
                    "-o",
                    out.to_str().unwrap(),
                ],
            );
            assert_eq!(o.status.code(), Some(1), "{flag} {value} {backend}");
            let e = String::from_utf8_lossy(&o.stderr).into_owned();
            assert!(
                one_line(&e).contains(flag) && e.contains("must be 1 to"),
                "{e}"
            );
        }
    }
    assert!(!out.exists());
    let bundle = engine_tiny();
    let e = failed(&faceret(&[
        "bench",
        bundle.to_str().unwrap(),
        "--batch",
        "100000000",
    ]));
    assert!(one_line(&e).contains("--batch 1 to"), "{e}");
}

/// Issue 18: `--part Nope` on a five-mesh avatar said `(it has: no triangle meshes)`.
#[test]
fn a_part_that_names_nothing_lists_what_the_avatar_has() {
    let dir = tempfile::tempdir().unwrap();
    let avatar = repo().join("tests/fixtures/avatar_tiny/avatar.glb");
    let out = dir.path().join("o.glb");
    let e = failed(&run_take(
        dir.path(),
        &[
            "--into",
            avatar.to_str().unwrap(),
            "--part",
            "Nope",
            "-o",
            out.to_str().unwrap(),
        ],
    ));
    let line = one_line(&e);
    assert!(
        line.contains("--part 'Nope' names no mesh or node")
            && line.contains("Head (")
            && !line.contains("no triangle meshes"),
        "{e}"
    );
}

/// Issue 18: `"units": "furlong"` in faceret.json read as a wrong `--units`.
#[test]
fn a_unit_the_manifest_gets_wrong_is_the_manifests_error() {
    let dir = tempfile::tempdir().unwrap();
    let bundle = bundle_copy(dir.path());
    let manifest = bundle.join("faceret.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    m["units"] = serde_json::json!("furlong");
    std::fs::write(&manifest, m.to_string()).unwrap();
    let rig = engine_tiny().join("a_rest.glb");
    let csv = take(dir.path(), 4);
    let out = dir.path().join("o.glb");
    let e = failed(&faceret(&[
        "run",
        rig.to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "--model",
        bundle.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--backend",
        "native",
    ]));
    let line = one_line(&e);
    assert!(
        line.contains("faceret.json: the 'units' of character 'b' is 'furlong'")
            && line.contains("pass --units to override"),
        "{e}"
    );
}

/// Issue 18: `--exact` counted the frames after resampling at 30 fps, so a 1000-key take at
/// 24 fps was refused as "1249 frames" with no word of why; the error now says, and `--fps 24`
/// takes it.
#[test]
fn the_exact_limit_says_a_gltf_take_is_resampled() {
    let dir = tempfile::tempdir().unwrap();
    let rig = faceret::io::load_mesh(&engine_tiny().join("a_rest.glb")).unwrap();
    let names: Vec<String> = rig.morph_targets.iter().map(|t| t.name.clone()).collect();
    let frames = 1000;
    let values: Vec<f32> = (0..frames * names.len())
        .map(|i| ((i / names.len()) % 24) as f32 / 24.0)
        .collect();
    let anim = Animation {
        name: "take24".into(),
        fps: 24.0,
        data: AnimationData::Weights { names, values },
    };
    let take = dir.path().join("take24.glb");
    faceret::io::gltf_write::write_glb(&take, &rig, &[anim]).unwrap();
    let model = engine_tiny();
    let out = dir.path().join("o.glb");
    let base = [
        "run",
        take.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--exact",
        "--backend",
        "native",
    ];
    let e = failed(&faceret(&base));
    let line = one_line(&e);
    assert!(
        line.contains("take24.glb") && line.contains("sampled at 30 fps") && line.contains("--fps"),
        "{e}"
    );
    let text = ok(&faceret(&[&base[..], &["--fps", "24"]].concat()));
    assert!(text.contains("retargeted 1000 frames"), "{text}");
}

/// Issue 18: 10⁵ CSV columns of one name took quadratic time in the curve report (10.7 s), and
/// a 100 MB header 1 GB. A take now has at most `MAX_COLUMNS` columns, which bind and are
/// reported in linear time (not asserted: the machine may be busy; the time is printed).
#[test]
fn wide_takes_are_limited_and_many_curves_of_one_name_are_reported() {
    use faceret::io::livelink::MAX_COLUMNS;
    let dir = tempfile::tempdir().unwrap();
    let wide = |n: usize| {
        let mut text = format!(
            "Timecode,BlendShapeCount,{}\n",
            vec!["JawOpen"; n].join(",")
        );
        for f in 0..3 {
            text += &format!("00:00:00:{:02}.000,1,{}\n", 2 * f, vec!["0.5"; n].join(","));
        }
        let csv = dir.path().join(format!("wide{n}.csv"));
        std::fs::write(&csv, text).unwrap();
        csv
    };
    let rig = engine_tiny().join("a_rest.glb");
    let model = engine_tiny();
    let out = dir.path().join("o.glb");
    let run = |csv: &Path| {
        faceret(&[
            "run",
            rig.to_str().unwrap(),
            "--curves",
            csv.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--backend",
            "native",
        ])
    };
    let n = MAX_COLUMNS - 2;
    let started = std::time::Instant::now();
    let text = ok(&run(&wide(n)));
    assert!(
        text.contains(&format!("curves: {n} of {n} drive")),
        "{}",
        &text[..200]
    );
    println!(
        "{n} curves of one name: {:.2} s",
        started.elapsed().as_secs_f64()
    );
    let e = failed(&run(&wide(MAX_COLUMNS)));
    let line = one_line(&e);
    assert!(
        line.contains("wide10000.csv:1: the header has 10002 columns, more than the 10000"),
        "{e}"
    );
}
