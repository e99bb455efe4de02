//! The viewer, for real: started under Xvfb (Mesa's software OpenGL) on the demo data, it jumps
//! to two frames, takes a screenshot of its own window at each (egui's screenshot command)
//! and writes them; the test checks the pixels.
//!
//! Skips with a note when `xvfb-run` is missing, unless `FACERET_REQUIRE_XVFB=1` (CI).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn find_in_path(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join(name))
            .find(|p| p.is_file())
    })
}

fn xvfb_run() -> Option<PathBuf> {
    let found = find_in_path("xvfb-run");
    if found.is_none() {
        if std::env::var("FACERET_REQUIRE_XVFB").as_deref() == Ok("1") {
            panic!(
                "xvfb-run is not installed but FACERET_REQUIRE_XVFB=1 (apt-get install xvfb xauth)"
            );
        }
        eprintln!("SKIPPED: xvfb-run not found (apt-get install xvfb xauth to run this test)");
    }
    found
}

struct Image {
    width: usize,
    height: usize,
    rgba: Vec<u8>,
}

impl Image {
    fn load(path: &Path) -> Image {
        let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut reader = png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .unwrap();
        let mut rgba = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut rgba).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgba);
        rgba.truncate(info.buffer_size());
        Image {
            width: info.width as usize,
            height: info.height as usize,
            rgba,
        }
    }

    fn px(&self, x: usize, y: usize) -> [i32; 3] {
        let i = 4 * (y * self.width + x);
        [0, 1, 2].map(|c| i32::from(self.rgba[i + c]))
    }
}

fn diff(a: [i32; 3], b: [i32; 3]) -> i32 {
    (0..3).map(|c| (a[c] - b[c]).abs()).sum()
}

/// Pixels of the half `[x0, x1)` (rows inside the views) that are not the view's background:
/// each row's background is read at the half's outer edge, where no mesh is drawn.
fn foreground(img: &Image, x0: usize, x1: usize) -> (usize, usize, usize) {
    let (y0, y1) = (img.height / 8, img.height * 7 / 8);
    let mut fg = 0;
    let mut colours = std::collections::HashSet::new();
    for y in y0..y1 {
        let bg = img.px(x1 - 4, y);
        for x in x0 + 8..x1 - 8 {
            let p = img.px(x, y);
            if diff(p, bg) > 40 {
                fg += 1;
                colours.insert(p);
            }
        }
    }
    (fg, (y1 - y0) * (x1 - x0 - 16), colours.len())
}

fn changed(a: &Image, b: &Image, x0: usize, x1: usize) -> usize {
    let mut n = 0;
    for y in a.height / 8..a.height * 7 / 8 {
        for x in x0..x1 {
            if diff(a.px(x, y), b.px(x, y)) > 24 {
                n += 1;
            }
        }
    }
    n
}

/// Runs the viewer under `xvfb-run` with `args`; returns its stdout (panics on failure).
fn run_viewer(xvfb: &Path, args: &[std::ffi::OsString]) -> String {
    let mut child = Command::new(xvfb)
        .args(["-a", "-s", "-screen 0 1400x900x24"])
        .arg(env!("CARGO_BIN_EXE_faceret-viewer"))
        .args(args)
        .env("LIBGL_ALWAYS_SOFTWARE", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("xvfb-run starts");
    let deadline = Instant::now() + Duration::from_secs(240);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the viewer did not finish within 240 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        status.success(),
        "the viewer failed ({status})\nstdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn demo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo")
}

fn shot(frame: usize, path: &Path) -> [std::ffi::OsString; 2] {
    [
        "--screenshot-at".into(),
        format!("{frame}:{}", path.display()).into(),
    ]
}

#[test]
fn the_viewer_draws_both_views_and_plays_the_target() {
    let Some(xvfb) = xvfb_run() else {
        return;
    };
    let demo = demo();
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (
        dir.path().join("frame10.png"),
        dir.path().join("frame50.png"),
    );
    let mut args: Vec<std::ffi::OsString> = vec![
        demo.join("source_test_anim.glb").into(),
        "--gt".into(),
        demo.join("target_test_gt.glb").into(),
        // Wider than the Xvfb screen (1400x900): the screenshot still has the size asked for
        // (eframe would shrink the window to the screen).
        "--window-size".into(),
        "1500x560".into(),
        "--no-engine".into(),
    ];
    args.extend(shot(10, &a));
    args.extend(shot(50, &b));
    let log = run_viewer(&xvfb, &args);
    let (a, b) = (Image::load(&a), Image::load(&b));
    assert_eq!((a.width, a.height), (1500, 560), "the asked window size");
    assert_eq!((a.width, a.height), (b.width, b.height));
    let mid = a.width / 2;

    // Not blank: many colours over the whole window.
    let mut all: Vec<[u8; 4]> = a
        .rgba
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect();
    all.sort_unstable();
    all.dedup();
    assert!(all.len() > 500, "only {} colours: blank?", all.len());

    // Both views drawn: a large part of each half is mesh, smoothly shaded (many tones).
    for (name, x0, x1) in [("source", 0, mid), ("target", mid, a.width)] {
        let (fg, area, tones) = foreground(&a, x0, x1);
        let share = fg as f64 / area as f64;
        assert!(
            share > 0.15,
            "{name} view: {:.1}% foreground\n{log}",
            share * 100.0
        );
        assert!(tones > 200, "{name} view: {tones} tones, not shaded");
    }

    // The target view changes between frames 10 and 50 of the moving test animation (and so
    // does the source, in sync).
    let half_area = (a.height * 3 / 4) * (a.width - mid);
    for (name, x0, x1) in [("target", mid, a.width), ("source", 0, mid)] {
        let n = changed(&a, &b, x0, x1);
        assert!(
            n as f64 > 0.003 * half_area as f64,
            "{name} view: only {n} pixels changed between frames 10 and 50"
        );
    }
}

/// With the demo bundle (when the trainer has written it) the right view is the engine's
/// output, coloured by its error against the ground truth.
#[test]
fn the_engine_and_its_heatmap_on_the_demo_bundle() {
    let Some(xvfb) = xvfb_run() else {
        return;
    };
    let demo = demo();
    if !demo.join("faceret.json").is_file() {
        eprintln!("SKIPPED: no demo bundle (models/demo/faceret.json)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("heat.png");
    let mut args: Vec<std::ffi::OsString> = vec![
        demo.join("source_test_anim.glb").into(),
        "--gt".into(),
        demo.join("target_test_gt.glb").into(),
        "--heatmap".into(),
        "--window-size".into(),
        "960x560".into(),
    ];
    args.extend(shot(63, &png));
    let log = run_viewer(&xvfb, &args);
    if log.contains("engine not running") {
        eprintln!("SKIPPED: the engine did not start here:\n{log}");
        return;
    }
    assert!(log.contains("engine"), "{log}");
    let img = Image::load(&png);
    let mid = img.width / 2;
    let (fg, area, _) = foreground(&img, mid, img.width);
    assert!(
        fg as f64 > 0.15 * area as f64,
        "target view not drawn\n{log}"
    );
    // Heatmap colours are saturated (the plain target is a pale blue-grey): count them.
    let mut saturated = 0;
    for y in img.height / 8..img.height * 7 / 8 {
        for x in mid + 8..img.width - 90 {
            let p = img.px(x, y);
            let (hi, lo) = (p.iter().max().unwrap(), p.iter().min().unwrap());
            if hi - lo > 90 {
                saturated += 1;
            }
        }
    }
    assert!(
        saturated as f64 > 0.5 * fg as f64,
        "{saturated} saturated of {fg} mesh pixels: no heatmap?"
    );
}
