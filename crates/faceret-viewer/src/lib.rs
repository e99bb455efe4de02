//! faceret-viewer: the previewer of faceret. One window, two 3D views playing in sync: the
//! source animation on the left; on the right the target — a retargeted output file, the
//! engine running a model bundle, or a ground truth — with wireframe, landmarks, landmark
//! regions, an error heatmap, a landmark editor and a frame-time readout.
//!
//! The logic is in plain modules tested without a window: [`timeline`], [`camera`],
//! [`picking`], [`editor`], [`session`] (what is loaded, what each view shows), [`shading`];
//! [`app`] is the egui UI and [`render`] the OpenGL drawing (eframe's glow backend).

pub mod app;
pub mod args;
pub mod camera;
pub mod editor;
pub mod engine;
pub mod live;
pub mod picking;
pub mod reference;
pub mod render;
pub mod scene;
pub mod session;
pub mod shading;
pub mod stats;
pub mod synthetic;
pub mod timeline;

use std::path::Path;
use std::sync::{Arc, Mutex};

use anyhow::{anyhow, Context as _};
use eframe::egui;

pub use args::ViewArgs;

use crate::app::{Startup, ViewerApp};
use crate::scene::FileRole;
use crate::session::Session;

/// Loads what `args` names (failing on bad files before any window opens).
pub fn load_session(args: &ViewArgs) -> anyhow::Result<(Session, Vec<String>)> {
    let mut session = Session::new(args.mm_per_unit, args.no_engine);
    let mut messages = Vec::new();
    if let Some(n) = args.bench_synthetic {
        let (source, target) = synthetic::bench_pair(n)?;
        session.source = Some(source);
        session.target_file = Some(target);
        session.version += 1;
        return Ok((session, messages));
    }
    if let Some(src) = &args.source {
        messages.push(session.open(src, FileRole::Source)?);
    }
    let bundle = args.model.clone().or_else(|| {
        // A bundle in the source's folder is used when none is named.
        let dir = args.source.as_deref()?.parent()?;
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        dir.join(faceret::bundle::MANIFEST)
            .is_file()
            .then(|| dir.to_path_buf())
    });
    if let Some(dir) = &bundle {
        match session.open_bundle(dir) {
            Ok(m) => messages.push(m),
            // A named bundle must load; a found one may be ignored with a note.
            Err(e) if args.model.is_none() => {
                messages.push(format!("ignoring the bundle in {}: {e:#}", dir.display()))
            }
            Err(e) => return Err(e),
        }
    }
    if let Some(t) = &args.target {
        messages.push(session.open(t, FileRole::Retargeted)?);
    }
    if let Some(gt) = &args.gt {
        messages.push(session.open(gt, FileRole::GroundTruth)?);
    }
    if let Some(l) = &args.source_landmarks {
        messages.push(session.open(l, FileRole::SourceLandmarks)?);
    }
    if let Some(l) = &args.target_landmarks {
        messages.push(session.open(l, FileRole::TargetLandmarks)?);
    }
    Ok((session, messages))
}

/// Opens the viewer window and runs until it is closed. With `--screenshot-at` or
/// `--bench-frames` it closes itself when done and returns what it did.
pub fn run(args: ViewArgs) -> anyhow::Result<()> {
    check_scripted_run(&args)?;
    let (session, messages) = load_session(&args)?;
    let automated = args.bench_frames.is_some() || !args.screenshots.is_empty();
    if automated {
        // Scripted runs report what they loaded (the window's status line is not read).
        for m in &messages {
            println!("{m}");
        }
    }
    let title = match &session.source {
        Some(t) => format!("faceret viewer — {}", t.label),
        None => "faceret viewer".to_string(),
    };
    let outcome: app::Outcome = Arc::new(Mutex::new(None));
    let startup = startup(&args, session, messages, outcome.clone());
    eframe::run_native(
        "faceret viewer",
        native_options(
            args.window_size,
            args.bench_frames.is_none(),
            args.screenshots.is_empty(),
            title,
        ),
        Box::new(move |cc| Ok(Box::new(ViewerApp::new(cc, startup)))),
    )
    .map_err(|e| anyhow!("{e}"))
    .context(
        "cannot open the viewer window (no display? on a headless machine run it under \
         `xvfb-run -a`; see docs/viewer.md, Headless / CI, for the packages)",
    )?;
    let result = outcome.lock().map(|o| o.clone()).unwrap_or(None);
    match result {
        Some(Err(e)) => Err(anyhow!(e)),
        None if automated => Err(anyhow!("the viewer closed before it finished")),
        _ => Ok(()),
    }
}

/// The benchmark and screenshot options make sense (before any file is read).
fn check_scripted_run(args: &ViewArgs) -> anyhow::Result<()> {
    if args.bench_synthetic.is_some() && args.bench_frames.is_none() {
        return Err(anyhow!("--bench-synthetic needs --bench-frames N"));
    }
    if args.bench_frames == Some(0) {
        return Err(anyhow!("--bench-frames needs at least 1 frame"));
    }
    for (_, p) in &args.screenshots {
        if p.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
            != Some("png")
        {
            return Err(anyhow!("{}: screenshots are written as .png", p.display()));
        }
    }
    Ok(())
}

/// What the app starts with, from the command line and the loaded session.
fn startup(
    args: &ViewArgs,
    session: Session,
    messages: Vec<String>,
    outcome: app::Outcome,
) -> Startup {
    Startup {
        session,
        frame: args.frame,
        play: args.play,
        wireframe: args.wireframe,
        landmarks: args.landmarks,
        regions: args.regions,
        heatmap: args.heatmap,
        edit: args.edit_landmarks,
        orbit: args.orbit,
        screenshots: args.screenshots.clone(),
        bench_frames: args.bench_frames,
        messages,
        outcome,
    }
}

/// A live stream to show (`faceret live --view`): the feed the live loop pushes to, A's and
/// B's rest meshes (what the feed's frames pose) with their labels, and screenshots to take
/// once their frames have come.
pub struct LiveView {
    pub feed: Arc<live::LiveFeed>,
    pub source: (String, faceret::Mesh),
    pub target: (String, faceret::Mesh),
    pub screenshots: Vec<(usize, std::path::PathBuf)>,
    pub window_size: (f32, f32),
}

/// Opens the viewer on a live feed and runs until the window is closed, the feed is closed,
/// or the screenshots are written.
pub fn run_live(view: LiveView) -> anyhow::Result<()> {
    let session = Session::live(view.feed, view.source, view.target)?;
    let automated = !view.screenshots.is_empty();
    let window_size = view.window_size;
    let outcome: app::Outcome = Arc::new(Mutex::new(None));
    let startup = Startup {
        session,
        frame: 0,
        play: true,
        wireframe: false,
        landmarks: false,
        regions: false,
        heatmap: false,
        edit: None,
        orbit: (0.0, 0.0),
        screenshots: view.screenshots,
        bench_frames: None,
        messages: vec!["live: waiting for frames".into()],
        outcome: outcome.clone(),
    };
    eframe::run_native(
        "faceret viewer",
        native_options(window_size, true, !automated, "faceret live".into()),
        Box::new(move |cc| Ok(Box::new(ViewerApp::new(cc, startup)))),
    )
    .map_err(|e| anyhow!("{e}"))
    .context(
        "cannot open the viewer window (no display? on a headless machine run it under \
         `xvfb-run -a`; see docs/viewer.md, Headless / CI, for the packages)",
    )?;
    let result = outcome.lock().map(|o| o.clone()).unwrap_or(None);
    match result {
        Some(Err(e)) if automated => Err(anyhow!(e)),
        None if automated => Err(anyhow!("the viewer closed before it finished")),
        _ => Ok(()),
    }
}

/// The window: its title and size, OpenGL (glow) with a depth buffer, no vsync while
/// benchmarking. eframe shrinks a window to fit the monitor; screenshots (`clamp` false) keep
/// the size asked for (under `xvfb-run`, whose screen is 1280x1024 unless `-s` says
/// otherwise, a `--window-size 1600x900` shot came out 1280x900).
fn native_options(
    window_size: (f32, f32),
    vsync: bool,
    clamp: bool,
    title: String,
) -> eframe::NativeOptions {
    let (w, h) = window_size;
    // Multisampling doubles the frame time of Mesa's software rasteriser; opt in on a GPU.
    let msaa = std::env::var("FACERET_VIEWER_MSAA")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0u16);
    eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title(title)
            .with_inner_size([w, h])
            .with_min_inner_size([480.0, 320.0])
            .with_clamp_size_to_monitor_size(clamp)
            .with_drag_and_drop(true),
        renderer: eframe::Renderer::Glow,
        depth_buffer: 24,
        multisampling: msaa,
        glow_options: eframe::egui_glow::GlowConfiguration {
            vsync,
            ..Default::default()
        },
        persist_window: false,
        ..Default::default()
    }
}
