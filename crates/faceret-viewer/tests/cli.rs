//! The `faceret-viewer` command line refuses bad input before any window opens (no display
//! needed), with an error naming the file and the problem.

use std::process::Command;

fn viewer(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_faceret-viewer"))
        .args(args)
        // No display: a window must never be attempted for these.
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("the viewer runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn missing_and_broken_files_are_named() {
    let (ok, err) = viewer(&["/nonexistent/anim.glb"]);
    assert!(!ok);
    assert!(
        err.contains("/nonexistent/anim.glb") && err.contains("No such file"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("broken.glb");
    std::fs::write(&broken, b"glTF\x02\0\0\0\xff\xff\xff\xff").unwrap();
    let (ok, err) = viewer(&[broken.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("broken.glb"), "{err}");
    let demo = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/demo/source_test_anim.glb"
    );
    let (ok, err) = viewer(&[demo, "--gt", "/nonexistent/gt.glb"]);
    assert!(!ok);
    assert!(err.contains("/nonexistent/gt.glb"), "{err}");
    let (ok, err) = viewer(&[demo, "--model", dir.path().to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("faceret.json"), "{err}");
}

#[test]
fn bad_options_are_refused() {
    let (ok, err) = viewer(&["--bench-synthetic", "9409"]);
    assert!(!ok && err.contains("--bench-frames"), "{err}");
    let (ok, err) = viewer(&["--screenshot-at", "3:/tmp/x.jpg"]);
    assert!(!ok && err.contains(".png"), "{err}");
    let (ok, err) = viewer(&["--window-size", "huge"]);
    assert!(!ok && err.contains("WIDTHxHEIGHT"), "{err}");
}

#[test]
fn without_a_display_the_error_says_what_to_do() {
    let demo = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/demo/source_test_anim.glb"
    );
    let (ok, err) = viewer(&[demo]);
    assert!(!ok);
    assert!(err.contains("xvfb-run"), "{err}");
}
