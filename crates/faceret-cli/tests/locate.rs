//! The program finds the demo bundle, `faceret bench`'s script and the ONNX Runtime library at
//! run time, beside itself, not at the path of the checkout it was built in and never in the
//! current folder or its parents (issue 18: a `.faceret/lib`, `tests/engine_bench.py` or
//! `models/demo` planted above the current folder was loaded, run or used): run from a
//! temporary folder, a copy of the program (hard-linked into another temporary folder, so
//! nothing of a checkout is near it) finds nothing unless told (`FACERET_MODELS`,
//! `FACERET_ENGINE_BENCH`) or placed beside it, and says where it looked; the program in this
//! checkout's target folder finds the checkout's.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::copy_dir;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn fixture() -> PathBuf {
    repo().join("tests/fixtures/engine_tiny")
}

/// The program, hard-linked (or copied) into `dir`.
fn program_in(dir: &Path) -> PathBuf {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_faceret"));
    let copy = dir.join("faceret");
    if std::fs::hard_link(&exe, &copy).is_err() {
        std::fs::copy(&exe, &copy).unwrap();
    }
    copy
}

/// Runs `program` in `cwd` with the variables that name places unset, or set as given.
fn run_in(program: &Path, cwd: &Path, env: &[(&str, &Path)], args: &[&str]) -> Output {
    let mut cmd = Command::new(program);
    cmd.args(args).current_dir(cwd);
    for var in [
        "FACERET_MODELS",
        "FACERET_ENGINE_BENCH",
        "ORT_DYLIB_PATH",
        "VIRTUAL_ENV",
        "FACERET_VENV",
    ] {
        cmd.env_remove(var);
    }
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run faceret")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A rig with a Live Link Face take driving it, for `faceret run RIG --curves CSV`.
fn take(dir: &Path) -> (PathBuf, PathBuf) {
    let rig = dir.join("rig.glb");
    std::fs::copy(fixture().join("a_rest.glb"), &rig).unwrap();
    let mut csv = String::from("Timecode,BlendShapeCount,JawOpen\n");
    for f in 0..4 {
        csv += &format!("00:00:00:{:02}.000,1,{}\n", f, f as f32 / 3.0);
    }
    let take = dir.join("take.csv");
    std::fs::write(&take, csv).unwrap();
    (rig, take)
}

#[test]
fn the_demo_bundle_is_found_at_run_time() {
    let t = tempfile::tempdir().unwrap();
    let (bin, cwd) = (t.path().join("bin"), t.path().join("work/deep"));
    std::fs::create_dir_all(&bin).unwrap();
    std::fs::create_dir_all(&cwd).unwrap();
    let program = program_in(&bin);
    let (rig, csv) = take(&cwd);
    let out_glb = cwd.join("out.glb");
    let args = [
        "run",
        rig.to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "-o",
        out_glb.to_str().unwrap(),
        "--backend",
        "native",
        "--threads",
        "1",
    ];

    // Nothing near: the error says where it looked and what to pass.
    let out = run_in(&program, &cwd, &[], &args);
    assert!(!out.status.success());
    let e = stderr(&out);
    for part in [
        "no demo bundle found",
        "never searched",
        bin.to_str().unwrap(),
        "--model",
        "FACERET_MODELS",
    ] {
        assert!(e.contains(part), "{part}: {e}");
    }

    // FACERET_MODELS names the folder holding demo/.
    let models = t.path().join("my_models");
    copy_dir(&fixture(), &models.join("demo"));
    let out = run_in(&program, &cwd, &[("FACERET_MODELS", &models)], &args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("my_models/demo"), "{}", stdout(&out));
    assert!(out_glb.is_file());

    // ... and when it holds none, that is the error (no fallback).
    let out = run_in(&program, &cwd, &[("FACERET_MODELS", &cwd)], &args);
    let e = stderr(&out);
    assert!(
        !out.status.success() && e.contains("FACERET_MODELS="),
        "{e}"
    );

    // models/demo of a parent of the current folder is not used (it was, before issue 18)...
    copy_dir(&fixture(), &t.path().join("work/models/demo"));
    let out = run_in(&program, &cwd, &[], &args);
    assert!(!out.status.success(), "{}", stdout(&out));
    assert!(
        stderr(&out).contains("no demo bundle found"),
        "{}",
        stderr(&out)
    );
    // ... but models/demo above the program is.
    copy_dir(&fixture(), &t.path().join("models/demo"));
    let out = run_in(&program, &cwd, &[], &args);
    assert!(out.status.success(), "{}", stderr(&out));
    let used = t.path().join("models/demo").display().to_string();
    assert!(stdout(&out).contains(&used), "{}", stdout(&out));
}

/// A library planted in `.faceret/lib` of a parent of the current folder is never loaded.
#[test]
fn a_library_above_the_current_folder_is_not_loaded() {
    let t = tempfile::tempdir().unwrap();
    let (bin, cwd) = (t.path().join("bin"), t.path().join("work/deep"));
    std::fs::create_dir_all(&bin).unwrap();
    std::fs::create_dir_all(&cwd).unwrap();
    let program = program_in(&bin);
    let planted = t.path().join("work/.faceret/lib");
    std::fs::create_dir_all(&planted).unwrap();
    let library = planted.join("libonnxruntime.so.1.31.1");
    std::fs::write(
        &library,
        b"not a library: loading it would fail and name it",
    )
    .unwrap();
    let (rig, csv) = take(&cwd);
    let glb = cwd.join("out.glb");
    let model = fixture();
    let args = [
        "run",
        rig.to_str().unwrap(),
        "--curves",
        csv.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "-o",
        glb.to_str().unwrap(),
        "--backend",
        "ort",
    ];
    let out = run_in(&program, &cwd, &[], &args);
    let said = format!("{}{}", stdout(&out), stderr(&out));
    assert!(
        !said.contains(planted.to_str().unwrap()),
        "the planted library was looked at: {said}"
    );
}

#[test]
fn the_checkouts_demo_bundle_is_found_from_its_target_folder() {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_faceret"));
    let exe = exe.canonicalize().unwrap_or(exe);
    if !exe.starts_with(repo()) || !repo().join("models/demo/faceret.json").is_file() {
        eprintln!(
            "SKIPPED: the program ({}) is not in this checkout's target folder, or the checkout \
             has no demo bundle",
            exe.display()
        );
        return;
    }
    let t = tempfile::tempdir().unwrap();
    // The bundle loads and the run fails only at the (missing) input.
    let missing = t.path().join("missing.glb");
    let out = run_in(
        &exe,
        t.path(),
        &[],
        &["run", missing.to_str().unwrap(), "--backend", "native"],
    );
    let e = stderr(&out);
    assert!(!out.status.success(), "{e}");
    assert!(
        e.contains("missing.glb") && !e.contains("no demo bundle"),
        "{e}"
    );
}

#[test]
fn bench_finds_its_script_at_run_time() {
    let t = tempfile::tempdir().unwrap();
    let bin = t.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let program = program_in(&bin);
    let fixture = fixture();
    let args = [
        "bench",
        fixture.to_str().unwrap(),
        "--backend",
        "native",
        "--threads",
        "1",
        "--frames",
        "3",
        "--batch",
        "2",
        "--seconds",
        "0.01",
        "--python",
        "/bin/sh",
    ];
    // A script planted above the current folder is not run (it was, before issue 18).
    let cwd = t.path().join("work/deep");
    std::fs::create_dir_all(&cwd).unwrap();
    std::fs::create_dir_all(t.path().join("work/tests")).unwrap();
    let marker = t.path().join("planted_ran");
    std::fs::write(
        t.path().join("work/tests/engine_bench.py"),
        format!("touch {}\n", marker.display()),
    )
    .unwrap();
    // Nothing near: the comparison is skipped with where it looked and what to do.
    let out = run_in(&program, &cwd, &[], &args);
    assert!(!marker.exists(), "the planted script ran");
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for part in [
        "python comparison: the companion script was not found",
        bin.to_str().unwrap(),
        "FACERET_ENGINE_BENCH",
        "--no-python",
    ] {
        assert!(text.contains(part), "{part}: {text}");
    }
    // FACERET_ENGINE_BENCH names it (here a stand-in that fails, run by --python /bin/sh).
    let script = t.path().join("stand_in.sh");
    std::fs::write(&script, "echo stand-in ran >&2; exit 3\n").unwrap();
    let out = run_in(
        &program,
        t.path(),
        &[("FACERET_ENGINE_BENCH", &script)],
        &args,
    );
    let text = stdout(&out);
    assert!(text.contains("stand_in.sh failed: stand-in ran"), "{text}");
    // Beside the program.
    std::fs::copy(&script, bin.join("engine_bench.py")).unwrap();
    let text = stdout(&run_in(&program, t.path(), &[], &args));
    assert!(
        text.contains("bin/engine_bench.py failed: stand-in ran"),
        "{text}"
    );
}
