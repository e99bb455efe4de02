//! The eframe application, one file per concern (the way rerun's viewer splits its app):
//! this module holds the state ([`ViewerApp`]), its start and the per-frame pass; `bars` the
//! menu bar and the timeline, `views` the two 3D views, `landmarks` the landmarks drawn on
//! them, `input` the keyboard and the mouse in the views, `editor_panel` and `picture` the
//! landmark editor, `dialogs` File > Open, the controls and drag and drop, `screenshots` and
//! `bench` the scripted runs (`--screenshot-at`, `--bench-frames`). The logic lives in the
//! plain modules (timeline, camera, picking, editor, session); these are the UI around them.

mod bars;
mod bench;
mod dialogs;
mod editor_panel;
mod input;
mod landmarks;
mod live;
mod picture;
mod screenshots;
mod views;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use eframe::egui::{self, Color32};
use eframe::glow;

use crate::args::EditSide;
use crate::camera::OrbitCamera;
use crate::render::MeshRenderer;
use crate::scene::FileRole;
use crate::session::{ErrorStats, Session};
use crate::stats::Rolling;
use crate::timeline::Timeline;

use bench::Bench;
use dialogs::OpenDialog;
use editor_panel::EditorUi;
pub use screenshots::save_png;
use screenshots::Shots;
use views::ViewState;

/// Where the outcome of a run (screenshots, benchmark) is reported to [`crate::run`].
pub type Outcome = Arc<Mutex<Option<Result<String, String>>>>;

/// Everything the app starts with (files already loaded, so bad input fails before a window
/// opens).
pub struct Startup {
    pub session: Session,
    pub frame: usize,
    pub play: bool,
    pub wireframe: bool,
    pub landmarks: bool,
    pub regions: bool,
    pub heatmap: bool,
    pub edit: Option<EditSide>,
    /// Initial camera yaw and pitch, degrees.
    pub orbit: (f32, f32),
    pub screenshots: Vec<(usize, PathBuf)>,
    pub bench_frames: Option<usize>,
    pub messages: Vec<String>,
    pub outcome: Outcome,
}

/// The views, by index into [`ViewerApp::views`].
const LEFT: usize = 0;
const RIGHT: usize = 1;

/// The status line under the timeline.
struct Status {
    text: String,
    error: bool,
    at: Instant,
}

pub struct ViewerApp {
    session: Session,
    timeline: Timeline,
    camera: OrbitCamera,
    wireframe: bool,
    show_landmarks: bool,
    regions: bool,
    heatmap: bool,
    heat_max_mm: f32,
    heat_scaled_for: Option<u64>,
    error_stats: Option<ErrorStats>,
    views: [ViewState; 2],
    renderer: Option<Arc<Mutex<MeshRenderer>>>,
    gl_error: Option<String>,
    editor: Option<EditorUi>,
    open_dialog: Option<OpenDialog>,
    show_help: bool,
    status: Option<Status>,
    frame_ms: Rolling,
    cpu_ms: Rolling,
    update_ms: Rolling,
    last_pass: Option<Instant>,
    timing_for: u64,
    bench: Option<Bench>,
    shots: Option<Shots>,
    outcome: Outcome,
    /// Live frames already taken in (`faceret live --view`).
    live_seen: u64,
}

impl ViewerApp {
    pub fn new(cc: &eframe::CreationContext<'_>, start: Startup) -> ViewerApp {
        let (renderer, gl_error) = renderer_for(cc);
        let mut visuals = egui::Visuals::dark();
        visuals.panel_fill = Color32::from_rgb(27, 29, 34);
        cc.egui_ctx.set_visuals(visuals);
        let timeline = starting_timeline(&start);
        let mut app = ViewerApp {
            timing_for: start.session.version,
            session: start.session,
            timeline,
            camera: starting_camera(start.orbit),
            wireframe: start.wireframe,
            show_landmarks: start.landmarks,
            regions: start.regions,
            heatmap: start.heatmap,
            heat_max_mm: 1.0,
            heat_scaled_for: None,
            error_stats: None,
            views: [ViewState::new(), ViewState::new()],
            renderer,
            gl_error,
            editor: None,
            open_dialog: None,
            show_help: false,
            status: None,
            frame_ms: Rolling::new(120),
            cpu_ms: Rolling::new(120),
            update_ms: Rolling::new(120),
            last_pass: None,
            bench: start.bench_frames.map(Bench::new),
            shots: Shots::new(start.screenshots),
            outcome: start.outcome,
            live_seen: 0,
        };
        if let Some(side) = start.edit {
            app.start_editor(side == EditSide::Target);
        }
        for m in start.messages {
            app.say(m, false);
        }
        app
    }

    /// Shows `text` in the status line (errors also on stderr).
    fn say(&mut self, text: impl Into<String>, error: bool) {
        let text = text.into();
        if error {
            eprintln!("faceret viewer: {text}");
        }
        self.status = Some(Status {
            text,
            error,
            at: Instant::now(),
        });
    }

    /// Opens a file in a role; its summary or its error goes to the status line.
    fn open(&mut self, path: &Path, role: FileRole) -> Result<(), String> {
        match self.session.open(path, role) {
            Ok(summary) => {
                self.say(summary, false);
                self.after_load();
                Ok(())
            }
            Err(e) => {
                let msg = format!("{e:#}");
                self.say(msg.clone(), true);
                Err(msg)
            }
        }
    }

    /// New content: the timeline follows the source's timing, the views recompute.
    fn after_load(&mut self) {
        if self.timing_for != self.session.version {
            self.follow_timing();
            self.timing_for = self.session.version;
        }
        self.invalidate_views();
        self.drop_stale_editor();
    }

    /// A new timeline when the session's frame count or rate changed, keeping the frame,
    /// looping and speed.
    fn follow_timing(&mut self) {
        let (frames, fps) = self.session.timing();
        if frames != self.timeline.frame_count() || f64::from(fps) != self.timeline.fps() {
            let frame = self.timeline.frame();
            let mut t = Timeline::new(frames, fps);
            t.looping = self.timeline.looping;
            t.set_speed(self.timeline.speed());
            t.set_frame(frame);
            self.timeline = t;
        }
    }

    /// Ends a scripted run: reports `result` to [`crate::run`] and closes the window.
    fn finish(&mut self, result: Result<String, String>, ctx: &egui::Context) {
        if let Ok(mut o) = self.outcome.lock() {
            if o.is_none() {
                *o = Some(result);
            }
        }
        self.shots = None;
        self.bench = None;
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }

    /// Times this pass: the wall-clock time since the last one (returned: it drives playback;
    /// egui's stable_dt is smoothed and runs slow when frames are slow) and eframe's CPU time.
    fn measure_pass(&mut self, frame: &eframe::Frame) -> f64 {
        let now = Instant::now();
        let dt = self
            .last_pass
            .map_or(0.0, |last| now.duration_since(last).as_secs_f64());
        if self.last_pass.is_some() {
            self.frame_ms.push(dt * 1e3);
        }
        self.last_pass = Some(now);
        if let Some(cpu) = frame.info().cpu_usage {
            self.cpu_ms.push(f64::from(cpu) * 1e3);
        }
        dt
    }

    /// Updates the views' buffers and returns how long that took, ms (recorded for the top
    /// bar's readout when there was work).
    fn timed_view_update(&mut self) -> f64 {
        let t0 = Instant::now();
        if self.update_views() {
            self.update_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        t0.elapsed().as_secs_f64() * 1e3
    }
}

/// The OpenGL mesh renderer, or why there is none.
fn renderer_for(
    cc: &eframe::CreationContext<'_>,
) -> (Option<Arc<Mutex<MeshRenderer>>>, Option<String>) {
    match cc.gl.as_ref() {
        Some(gl) => match MeshRenderer::new(gl) {
            Ok(r) => (Some(Arc::new(Mutex::new(r))), None),
            Err(e) => (None, Some(format!("OpenGL setup failed: {e}"))),
        },
        None => (
            None,
            Some("no OpenGL context (the glow renderer is needed)".into()),
        ),
    }
}

/// The session's timeline at the starting frame, playing when asked (never for screenshots).
fn starting_timeline(start: &Startup) -> Timeline {
    let (frames, fps) = start.session.timing();
    let mut timeline = Timeline::new(frames, fps);
    timeline.set_frame(start.frame);
    if start.play && start.screenshots.is_empty() {
        timeline.toggle_play();
    }
    timeline
}

/// The camera at the `--orbit` angles (degrees; the pitch within the camera's limits).
fn starting_camera(orbit: (f32, f32)) -> OrbitCamera {
    OrbitCamera {
        yaw: orbit.0.to_radians(),
        pitch: orbit
            .1
            .to_radians()
            .clamp(-OrbitCamera::MAX_PITCH, OrbitCamera::MAX_PITCH),
        ..OrbitCamera::default()
    }
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        let dt = self.measure_pass(frame);
        self.handle_drops(&ctx);
        self.shortcuts(&ctx);
        if self.bench.is_none() && self.shots.is_none() {
            // A long gap (idle while paused) counts little.
            self.timeline.advance(dt.min(0.25));
        }
        self.follow_live(&ctx);
        self.drive_screenshots(&ctx);
        let update_ms = self.timed_view_update();

        self.top_bar(ui);
        self.timeline_bar(ui);
        self.editor_panel(ui);
        self.views_ui(ui);
        self.dialogs(&ctx);
        self.drive_bench(&ctx, frame, update_ms);

        if let Some(dt) = self.timeline.until_next_frame() {
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(dt));
        }
    }

    fn clear_color(&self, _visuals: &egui::Visuals) -> [f32; 4] {
        [14.0 / 255.0, 15.0 / 255.0, 18.0 / 255.0, 1.0]
    }

    fn on_exit(&mut self, gl: Option<&glow::Context>) {
        if let (Some(gl), Some(r)) = (gl, &self.renderer) {
            if let Ok(mut r) = r.lock() {
                r.destroy(gl);
            }
        }
    }
}
