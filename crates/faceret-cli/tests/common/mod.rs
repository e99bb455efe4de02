//! What the CLI's integration tests share: the checkout, the fixture bundle, running the
//! `faceret` program and reading its outcome. Each test file is its own crate and uses only
//! some of these, hence the `dead_code` allowance.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use faceret::io::gltf::load_gltf;
use faceret::Mesh;

/// The checkout's root (the tests run the program from there).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The small untrained bundle of `tests/fixtures/engine_tiny`.
pub fn engine_tiny() -> PathBuf {
    repo().join("tests/fixtures/engine_tiny")
}

/// Copies the files of the folder `from` into `to` (made if missing).
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// A copy of the fixture bundle in `dir/bundle`, for a test that changes it (or that a broken
/// guard could damage).
pub fn bundle_copy(dir: &Path) -> PathBuf {
    let b = dir.join("bundle");
    copy_dir(&engine_tiny(), &b);
    b
}

/// Runs `faceret ARGS` in the checkout.
pub fn faceret(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_faceret"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("run faceret")
}

/// The standard output of a run that must have succeeded.
pub fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "faceret failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The standard error of a run that must have failed.
pub fn failed(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "faceret succeeded but should not have: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The mesh of a glTF file.
pub fn mesh(path: &Path) -> Mesh {
    load_gltf(path, 30.0).unwrap().mesh.unwrap()
}
