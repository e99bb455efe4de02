//! The eframe application: menus, the two 3D views, the timeline, the landmark editor, the
//! open dialog and drag and drop, screenshots and the benchmark. The logic lives in the plain
//! modules (timeline, camera, picking, editor, session); this file is the UI around them.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

use eframe::egui::{
    self, Align2, Color32, FontId, Key, PointerButton, Pos2, Rect, RichText, Sense, Shape, Stroke,
    Vec2,
};
use eframe::{egui_glow, glow};

use crate::args::EditSide;
use crate::camera::{Bounds, OrbitCamera, ScreenPoint, ViewProjection};
use crate::editor::LandmarkEditor;
use crate::picking::{nearest_on_screen, pick_vertex};
use crate::reference;
use crate::render::{DrawParams, MeshRenderer, SharedBuffers, ViewBuffers};
use crate::scene::FileRole;
use crate::session::{Coloring, ErrorStats, RightKind, Session};
use crate::shading::{heat_color, nice_ceiling};
use crate::stats::{Rolling, Summary};
use crate::timeline::Timeline;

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

const LEFT: usize = 0;
const RIGHT: usize = 1;
/// Pixels within which the cursor "hovers" a landmark.
const HOVER_RADIUS: f32 = 9.0;

#[derive(Debug, Clone, Copy, PartialEq)]
struct ViewKey {
    session: u64,
    frame: usize,
    rest: bool,
    regions: bool,
    heatmap: bool,
    heat_max: u32,
}

struct ViewState {
    buffers: SharedBuffers,
    key: Option<ViewKey>,
    bounds: Bounds,
    bounds_of: u64,
    error: Option<String>,
}

impl ViewState {
    fn new() -> Self {
        ViewState {
            buffers: Arc::new(Mutex::new(ViewBuffers::default())),
            key: None,
            bounds: Bounds::of(&[]),
            bounds_of: 0,
            error: None,
        }
    }
}

struct EditorUi {
    right: bool,
    editor: LandmarkEditor,
    derived: Option<Vec<u32>>,
    save_path: String,
    dragging: Option<(usize, Option<u32>)>,
}

struct OpenDialog {
    path: String,
    role: FileRole,
    error: Option<String>,
}

struct Status {
    text: String,
    error: bool,
    at: Instant,
}

struct Bench {
    frames: usize,
    warmup: usize,
    seen: usize,
    intervals: Vec<f64>,
    cpu: Vec<f64>,
    update: Vec<f64>,
    last: Option<Instant>,
}

struct Shots {
    queue: VecDeque<(usize, PathBuf)>,
    settle: u32,
    waited: u32,
    pending: Option<(PathBuf, mpsc::Receiver<Arc<egui::ColorImage>>)>,
    written: Vec<PathBuf>,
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
}

impl ViewerApp {
    pub fn new(cc: &eframe::CreationContext<'_>, start: Startup) -> ViewerApp {
        let (renderer, gl_error) = match cc.gl.as_ref() {
            Some(gl) => match MeshRenderer::new(gl) {
                Ok(r) => (Some(Arc::new(Mutex::new(r))), None),
                Err(e) => (None, Some(format!("OpenGL setup failed: {e}"))),
            },
            None => (
                None,
                Some("no OpenGL context (the glow renderer is needed)".into()),
            ),
        };
        let mut visuals = egui::Visuals::dark();
        visuals.panel_fill = Color32::from_rgb(27, 29, 34);
        cc.egui_ctx.set_visuals(visuals);
        let (frames, fps) = start.session.timing();
        let mut timeline = Timeline::new(frames, fps);
        timeline.set_frame(start.frame);
        if start.play && start.screenshots.is_empty() {
            timeline.toggle_play();
        }
        let mut app = ViewerApp {
            session: start.session,
            timeline,
            camera: OrbitCamera::default(),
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
            timing_for: 0,
            bench: start.bench_frames.map(|frames| Bench {
                frames,
                warmup: 10,
                seen: 0,
                intervals: Vec::with_capacity(frames),
                cpu: Vec::with_capacity(frames),
                update: Vec::with_capacity(frames),
                last: None,
            }),
            shots: (!start.screenshots.is_empty()).then(|| Shots {
                queue: start.screenshots.into_iter().collect(),
                settle: 0,
                waited: 0,
                pending: None,
                written: Vec::new(),
            }),
            outcome: start.outcome,
        };
        app.timing_for = app.session.version;
        app.camera.yaw = start.orbit.0.to_radians();
        app.camera.pitch = start
            .orbit
            .1
            .to_radians()
            .clamp(-OrbitCamera::MAX_PITCH, OrbitCamera::MAX_PITCH);
        if let Some(side) = start.edit {
            app.start_editor(side == EditSide::Target);
        }
        for m in start.messages {
            app.say(m, false);
        }
        app
    }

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
            let (frames, fps) = self.session.timing();
            if frames != self.timeline.frame_count() || f64::from(fps) != self.timeline.fps() {
                let frame = self.timeline.frame();
                let mut t = Timeline::new(frames, fps);
                t.looping = self.timeline.looping;
                t.set_speed(self.timeline.speed());
                t.set_frame(frame);
                self.timeline = t;
            }
            self.timing_for = self.session.version;
        }
        for v in &mut self.views {
            v.key = None;
        }
        if let Some(ed) = &self.editor {
            let n = if ed.right {
                self.session.right_vertex_count()
            } else {
                self.session.source.as_ref().map(|t| t.vertex_count())
            };
            if n != Some(ed.editor.vertex_count()) {
                self.editor = None;
            }
        }
    }

    fn start_editor(&mut self, right: bool) {
        let (n, mesh_path) = if right {
            (
                self.session.right_vertex_count(),
                self.session.right_track().and_then(|t| t.path.clone()),
            )
        } else {
            (
                self.session.source.as_ref().map(|t| t.vertex_count()),
                self.session.source.as_ref().and_then(|t| t.path.clone()),
            )
        };
        let Some(n) = n else {
            self.say(
                "open a mesh on that side before editing its landmarks",
                true,
            );
            return;
        };
        let existing = self.session.landmarks_for(right).cloned();
        let editor = match &existing {
            Some(lm) => LandmarkEditor::from_indices(n, &lm.indices),
            None => LandmarkEditor::new(n),
        };
        let save_path = default_save_path(
            existing.as_ref().and_then(|l| l.path.as_deref()),
            mesh_path.as_deref(),
            &self.session.inputs,
        );
        self.timeline.playing = false;
        let mut ui = EditorUi {
            right,
            editor,
            derived: None,
            save_path,
            dragging: None,
        };
        self.refresh_derived(&mut ui);
        self.editor = Some(ui);
        for v in &mut self.views {
            v.key = None;
        }
    }

    fn refresh_derived(&self, ed: &mut EditorUi) {
        ed.derived = None;
        if ed.editor.is_complete() {
            if let Some(rig) = self.side_rig(ed.right) {
                ed.derived = ed.editor.derived(&rig.positions).ok();
            }
        }
    }

    fn side_rig(&self, right: bool) -> Option<&faceret::Mesh> {
        if right {
            self.session.right_track().map(|t| t.rig())
        } else {
            self.session.source.as_ref().map(|t| t.rig())
        }
    }

    fn coloring(&self) -> Coloring {
        Coloring {
            regions: self.regions,
            heatmap: self.heatmap,
            heat_max_mm: self.heat_max_mm,
        }
    }

    /// Recomputes the views' buffers when the frame or the settings changed; true if it did.
    fn update_views(&mut self) -> bool {
        if self.heatmap && self.heat_scaled_for != Some(self.session.version) {
            if let Some(worst) = self.session.error_scale(32) {
                self.heat_max_mm = nice_ceiling(worst.max(1e-3));
            }
            self.heat_scaled_for = Some(self.session.version);
        }
        let frame = self.timeline.frame();
        let coloring = self.coloring();
        let editing = self.editor.as_ref().map(|e| e.right);
        let key = |rest: bool, heatmap: bool| ViewKey {
            session: self.session.version,
            frame,
            rest,
            regions: coloring.regions,
            heatmap,
            heat_max: coloring.heat_max_mm.to_bits(),
        };
        let left_key = key(editing == Some(false), false);
        let right_key = key(editing == Some(true), coloring.heatmap);
        let left_changed = self.views[LEFT].key != Some(left_key);
        let right_changed = left_changed || self.views[RIGHT].key != Some(right_key);
        if left_changed {
            let mut buf = self.views[LEFT].buffers.lock().expect("view buffers");
            self.session
                .compute_left(frame, left_key.rest, &coloring, &mut buf);
            self.views[LEFT].key = Some(left_key);
        }
        if right_changed {
            let left = self.views[LEFT].buffers.lock().expect("view buffers");
            let mut right = self.views[RIGHT].buffers.lock().expect("view buffers");
            match self.session.compute_right(
                frame,
                right_key.rest,
                &left.positions,
                &coloring,
                &mut right,
            ) {
                Ok(stats) => {
                    self.error_stats = stats;
                    self.views[RIGHT].error = None;
                }
                Err(e) => {
                    self.error_stats = None;
                    self.views[RIGHT].error = Some(format!("{e:#}"));
                }
            }
            self.views[RIGHT].key = Some(right_key);
        }
        for v in &mut self.views {
            let buf = v.buffers.lock().expect("view buffers");
            let id = buf.topology.as_ref().map_or(0, |t| t.id);
            if id != v.bounds_of {
                v.bounds = Bounds::of(&buf.positions);
                v.bounds_of = id;
            }
        }
        left_changed || right_changed
    }

    // -------------------------------------------------------------------------------- input

    fn shortcuts(&mut self, ctx: &egui::Context) {
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        let pressed = |k: Key| ctx.input(|i| i.key_pressed(k));
        let cmd = ctx.input(|i| i.modifiers.command);
        if pressed(Key::Space) {
            self.timeline.toggle_play();
        }
        if pressed(Key::ArrowRight) {
            self.timeline.step(1);
        }
        if pressed(Key::ArrowLeft) {
            self.timeline.step(-1);
        }
        if pressed(Key::Home) {
            self.timeline.set_frame(0);
        }
        if pressed(Key::End) {
            self.timeline.set_frame(self.timeline.last_frame());
        }
        if cmd && pressed(Key::O) {
            self.open_dialog_for(None);
        } else if cmd && pressed(Key::Z) {
            if let Some(mut ed) = self.editor.take() {
                ed.editor.undo();
                self.refresh_derived(&mut ed);
                self.editor = Some(ed);
            }
        } else if !cmd {
            if pressed(Key::R) {
                self.camera.reset();
            }
            if pressed(Key::W) {
                self.wireframe ^= true;
            }
            if pressed(Key::L) {
                self.show_landmarks ^= true;
            }
            if pressed(Key::G) {
                self.regions ^= true;
            }
            if pressed(Key::H) {
                self.heatmap ^= true;
            }
        }
    }

    fn open_dialog_for(&mut self, path: Option<PathBuf>) {
        let role = path.as_deref().map_or(FileRole::Source, FileRole::guess);
        self.open_dialog = Some(OpenDialog {
            path: path.map(|p| p.display().to_string()).unwrap_or_default(),
            role,
            error: None,
        });
    }

    fn handle_drops(&mut self, ctx: &egui::Context) {
        let mut dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect()
        });
        if dropped.is_empty() {
            return;
        }
        // Bundles and sources first, so landmarks and outputs find their meshes.
        dropped.sort_by_key(|p| match FileRole::guess(p) {
            FileRole::Bundle => 0,
            FileRole::Source => 1,
            FileRole::Retargeted | FileRole::GroundTruth => 2,
            _ => 3,
        });
        for p in dropped {
            let role = FileRole::guess(&p);
            if self.open(&p, role).is_ok() {
                self.say(
                    format!(
                        "opened {} as the {} (File > Open... to choose another role)",
                        p.display(),
                        role.label()
                    ),
                    false,
                );
            }
        }
    }

    // -------------------------------------------------------------------------------- panels

    fn top_bar(&mut self, ui: &mut egui::Ui) {
        egui::Panel::top("menu").show(ui, |ui| {
            egui::MenuBar::new().ui(ui, |ui| {
                {
                    ui.menu_button("File", |ui| {
                        if ui.button("Open...  (Ctrl+O)").clicked() {
                            self.open_dialog_for(None);
                            ui.close();
                        }
                        ui.separator();
                        if ui.button("Edit source landmarks").clicked() {
                            self.start_editor(false);
                            ui.close();
                        }
                        if ui.button("Edit target landmarks").clicked() {
                            self.start_editor(true);
                            ui.close();
                        }
                        ui.separator();
                        if ui.button("Quit").clicked() {
                            ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
                        }
                    });
                    ui.menu_button("View", |ui| {
                        if ui.button("Reset view  (R)").clicked() {
                            self.camera.reset();
                            ui.close();
                        }
                        ui.checkbox(&mut self.wireframe, "Wireframe  (W)");
                        ui.checkbox(&mut self.show_landmarks, "Landmarks  (L)");
                        ui.checkbox(&mut self.regions, "Landmark regions  (G)");
                        ui.checkbox(&mut self.heatmap, "Error heatmap  (H)");
                    });
                    ui.menu_button("Help", |ui| {
                        if ui.button("Controls").clicked() {
                            self.show_help = true;
                            ui.close();
                        }
                    });
                }
                ui.separator();
                ui.toggle_value(&mut self.wireframe, "Wireframe");
                ui.toggle_value(&mut self.show_landmarks, "Landmarks");
                ui.toggle_value(&mut self.regions, "Regions");
                let heat = self.session.heatmap_status();
                ui.add_enabled_ui(heat.is_ok(), |ui| {
                    ui.toggle_value(&mut self.heatmap, "Heatmap")
                        .on_disabled_hover_text(heat.clone().err().unwrap_or_default())
                        .on_hover_text(
                            "per-vertex error of the right view against the ground truth",
                        );
                });
                if self.heatmap && heat.is_ok() {
                    ui.add(
                        egui::DragValue::new(&mut self.heat_max_mm)
                            .range(0.01..=10_000.0)
                            .speed(0.05)
                            .max_decimals(2)
                            .prefix("0–")
                            .suffix(" mm"),
                    )
                    .on_hover_text("the top of the heatmap's colour scale (drag or type)");
                    if ui
                        .small_button("auto")
                        .on_hover_text("the largest error over the animation")
                        .clicked()
                    {
                        self.heat_scaled_for = None;
                    }
                }
                if ui.button("Reset view").clicked() {
                    self.camera.reset();
                }
                let options = self.session.right_options();
                if options.len() > 1 {
                    ui.separator();
                    ui.label("Right:");
                    let current = self.session.right();
                    egui::ComboBox::from_id_salt("right_view")
                        .selected_text(current.map_or("—", RightKind::label))
                        .show_ui(ui, |ui| {
                            for o in options {
                                if ui.selectable_label(current == Some(o), o.label()).clicked() {
                                    self.session.right_choice = Some(o);
                                    self.session.version += 1;
                                }
                            }
                        });
                }
                ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                    ui.label(RichText::new(self.perf_text()).monospace().size(12.0));
                });
            });
        });
    }

    fn perf_text(&self) -> String {
        let cpu = self.cpu_ms.summary().map_or(0.0, |s| s.median);
        let update = self.update_ms.summary().map_or(0.0, |s| s.median);
        match self.frame_ms.summary() {
            Some(s) if self.timeline.playing || self.bench.is_some() => format!(
                "frame {:5.1} ms ({:3.0} fps) · cpu {:4.1} · update {:4.1} ms",
                s.median,
                1000.0 / s.median.max(1e-3),
                cpu,
                update
            ),
            _ => format!("cpu {cpu:4.1} ms · update {update:4.1} ms"),
        }
    }

    fn timeline_bar(&mut self, ui: &mut egui::Ui) {
        egui::Panel::bottom("timeline").show(ui, |ui| {
            ui.add_space(4.0);
            ui.horizontal(|ui| {
                let t = &mut self.timeline;
                if icon_button(ui, Icon::First, "first frame (Home)").clicked() {
                    t.set_frame(0);
                }
                if icon_button(ui, Icon::Prev, "previous frame (Left arrow)").clicked() {
                    t.step(-1);
                }
                let play = if t.playing { Icon::Pause } else { Icon::Play };
                if icon_button(ui, play, "play / pause (Space)").clicked() {
                    t.toggle_play();
                }
                if icon_button(ui, Icon::Next, "next frame (Right arrow)").clicked() {
                    t.step(1);
                }
                if icon_button(ui, Icon::Last, "last frame (End)").clicked() {
                    t.set_frame(t.last_frame());
                }
                ui.checkbox(&mut t.looping, "loop");
                let mut speed = t.speed();
                ui.label("speed");
                if ui
                    .add(
                        egui::Slider::new(&mut speed, 0.1..=4.0)
                            .logarithmic(true)
                            .max_decimals(2)
                            .suffix("×"),
                    )
                    .changed()
                {
                    t.set_speed(speed);
                }
                ui.separator();
                let readout = format!(
                    "frame {:>4} / {:<4} {:6.2} / {:.2} s  {} fps",
                    t.frame(),
                    t.last_frame(),
                    t.frame() as f64 / t.fps(),
                    t.last_frame() as f64 / t.fps(),
                    t.fps()
                );
                ui.label(RichText::new(readout).monospace());
                let mut f = t.frame();
                ui.spacing_mut().slider_width = (ui.available_width() - 12.0).max(60.0);
                if ui
                    .add(egui::Slider::new(&mut f, 0..=t.last_frame()).show_value(false))
                    .on_hover_text("scrub")
                    .changed()
                {
                    t.set_frame(f);
                }
            });
            ui.add_space(2.0);
            if let Some(s) = &self.status {
                let color = if s.error {
                    Color32::from_rgb(255, 120, 110)
                } else {
                    Color32::from_gray(170)
                };
                if s.error || s.at.elapsed().as_secs() < 12 {
                    ui.label(RichText::new(&s.text).color(color).size(12.5));
                }
            }
            ui.add_space(2.0);
        });
    }

    fn editor_panel(&mut self, ui: &mut egui::Ui) {
        let Some(mut ed) = self.editor.take() else {
            return;
        };
        let mut close = false;
        egui::Panel::right("editor")
            .resizable(false)
            .exact_size(300.0)
            .show(ui, |ui| {
                ui.add_space(6.0);
                ui.heading(format!(
                    "Landmarks: {}",
                    if ed.right { "target" } else { "source" }
                ));
                ui.label(
                    RichText::new(
                        "Click a vertex to place the highlighted landmark; click a placed one (or \
                         a dot in the picture) to choose it, drag one to move it.",
                    )
                    .size(12.0)
                    .color(Color32::from_gray(175)),
                );
                ui.add_space(4.0);
                if let Some(i) = reference_picture(ui, &ed) {
                    let _ = ed.editor.select(i);
                }
                let cur = ed.editor.current();
                ui.add_space(4.0);
                ui.label(
                    RichText::new(format!("next: {cur} — {}", reference::landmark_name(cur)))
                        .strong()
                        .color(Color32::from_rgb(255, 214, 90)),
                );
                ui.label(format!(
                    "{} / 68 placed · 20 extra: {}",
                    ed.editor.placed_count(),
                    if ed.derived.is_some() {
                        "derived"
                    } else {
                        "derived once all 68 are placed"
                    }
                ));
                let mut changed = false;
                ui.horizontal(|ui| {
                    if ui.button("< prev").clicked() {
                        ed.editor.select_relative(-1);
                    }
                    if ui.button("next >").clicked() {
                        ed.editor.select_relative(1);
                    }
                    if ui.button("undo").on_hover_text("Ctrl+Z").clicked() {
                        changed |= ed.editor.undo();
                    }
                });
                ui.horizontal(|ui| {
                    if ui.button("clear this").clicked() {
                        ed.editor.clear_current();
                        changed = true;
                    }
                    if ui.button("clear all").clicked() {
                        ed.editor.clear_all();
                        changed = true;
                    }
                });
                if changed {
                    self.refresh_derived(&mut ed);
                }
                ui.add_space(8.0);
                ui.label("save as");
                ui.add(egui::TextEdit::singleline(&mut ed.save_path).desired_width(f32::INFINITY));
                ui.horizontal(|ui| {
                    if ui
                        .add_enabled(ed.editor.is_complete(), egui::Button::new("Save"))
                        .clicked()
                    {
                        self.save_landmarks(&mut ed);
                    }
                    if ui.button("Close editor").clicked() {
                        close = true;
                    }
                });
            });
        if !close {
            self.editor = Some(ed);
        }
        for v in &mut self.views {
            if close {
                v.key = None;
            }
        }
    }

    fn save_landmarks(&mut self, ed: &mut EditorUi) {
        let path = PathBuf::from(ed.save_path.trim());
        let Some(rig) = self.side_rig(ed.right) else {
            return;
        };
        match ed.editor.save(&path, &rig.positions, &self.session.inputs) {
            Ok(file) => {
                let positions = rig.positions.clone();
                match file.landmarks88(&positions, &path.display().to_string()) {
                    Ok(all) => {
                        let _ = self.session.set_landmarks(ed.right, path.clone(), all);
                        self.say(format!("saved {}", path.display()), false);
                    }
                    Err(e) => self.say(e.to_string(), true),
                }
            }
            Err(e) => self.say(e.to_string(), true),
        }
    }

    fn dialogs(&mut self, ctx: &egui::Context) {
        if let Some(mut dlg) = self.open_dialog.take() {
            let mut keep = true;
            let mut submit = false;
            egui::Window::new("Open a file")
                .collapsible(false)
                .resizable(false)
                .anchor(Align2::CENTER_CENTER, [0.0, 0.0])
                .show(ctx, |ui| {
                    ui.label("Path (a file, or a bundle folder):");
                    let edit = ui.add(
                        egui::TextEdit::singleline(&mut dlg.path)
                            .desired_width(460.0)
                            .hint_text("models/demo/source_test_anim.glb"),
                    );
                    if edit.changed() {
                        dlg.role = FileRole::guess(Path::new(dlg.path.trim()));
                    }
                    if edit.lost_focus() && ui.input(|i| i.key_pressed(Key::Enter)) {
                        submit = true;
                    }
                    ui.horizontal(|ui| {
                        ui.label("Open as:");
                        egui::ComboBox::from_id_salt("role")
                            .selected_text(dlg.role.label())
                            .show_ui(ui, |ui| {
                                for r in FileRole::ALL {
                                    ui.selectable_value(&mut dlg.role, r, r.label());
                                }
                            });
                    });
                    if let Some(e) = &dlg.error {
                        ui.label(RichText::new(e).color(Color32::from_rgb(255, 120, 110)));
                    }
                    ui.horizontal(|ui| {
                        submit |= ui.button("Open").clicked();
                        if ui.button("Cancel").clicked() {
                            keep = false;
                        }
                    });
                });
            if submit {
                let path = PathBuf::from(dlg.path.trim());
                match self.open(&path, dlg.role) {
                    Ok(()) => keep = false,
                    Err(e) => dlg.error = Some(e),
                }
            }
            if keep {
                self.open_dialog = Some(dlg);
            }
        }
        if self.show_help {
            egui::Window::new("Controls")
                .open(&mut self.show_help)
                .collapsible(false)
                .show(ctx, |ui| {
                    for (k, v) in [
                        ("left drag", "orbit (both views together)"),
                        ("right / middle drag, shift+drag", "pan"),
                        ("wheel", "zoom"),
                        ("double click, R", "reset the view"),
                        (
                            "Space, Left / Right, Home / End",
                            "play or pause, step, first / last frame",
                        ),
                        ("W L G H", "wireframe, landmarks, regions, heatmap"),
                        (
                            "Ctrl+O, drop files",
                            "open a source, bundle, output, ground truth, landmarks",
                        ),
                        ("editor: click / drag / Ctrl+Z", "place / move / undo"),
                    ] {
                        ui.horizontal(|ui| {
                            ui.label(RichText::new(k).monospace().strong());
                            ui.label(v);
                        });
                    }
                });
        }
    }

    // -------------------------------------------------------------------------------- views

    fn views_ui(&mut self, ui: &mut egui::Ui) {
        egui::CentralPanel::no_frame().show(ui, |ui| {
            let full = ui.available_rect_before_wrap();
            let gap = 2.0;
            let half = (full.width() - gap) / 2.0;
            let left = Rect::from_min_size(full.min, Vec2::new(half, full.height()));
            let right = Rect::from_min_size(
                Pos2::new(full.min.x + half + gap, full.min.y),
                Vec2::new(half, full.height()),
            );
            // The gap between the views shows the clear colour (no full-window fill: with
            // software OpenGL every full-window layer costs milliseconds).
            self.view_ui(ui, left, LEFT);
            self.view_ui(ui, right, RIGHT);
            self.drop_overlay(ui, full);
        });
    }

    fn drop_overlay(&self, ui: &egui::Ui, rect: Rect) {
        let hovered: Vec<PathBuf> = ui.input(|i| {
            i.raw
                .hovered_files
                .iter()
                .filter_map(|f| f.path.clone())
                .collect()
        });
        if hovered.is_empty() {
            return;
        }
        let painter = ui.painter();
        painter.rect_filled(rect, 0.0, Color32::from_black_alpha(170));
        let text = hovered
            .iter()
            .map(|p| {
                format!(
                    "{}: {}",
                    p.file_name()
                        .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
                    FileRole::guess(p).label()
                )
            })
            .collect::<Vec<_>>()
            .join("\n");
        painter.text(
            rect.center(),
            Align2::CENTER_CENTER,
            format!("drop to open\n{text}"),
            FontId::proportional(22.0),
            Color32::WHITE,
        );
    }

    fn view_ui(&mut self, ui: &mut egui::Ui, rect: Rect, side: usize) {
        let id = ui.scope_id().with(("view", side));
        let response = ui.interact(rect, id, Sense::click_and_drag());
        let painter = ui.painter_at(rect);
        // Background: a soft vertical gradient (drawn by the GL callback: an egui mesh over
        // the whole view costs a blended full-view pass on software OpenGL).
        const TOP: [u8; 3] = [58, 63, 74];
        const BOTTOM: [u8; 3] = [22, 24, 29];
        let bounds = self.views[side].bounds;
        let vp = self
            .camera
            .view_projection(&bounds, rect.width(), rect.height());
        let has_mesh = self.views[side]
            .buffers
            .lock()
            .map(|b| b.topology.is_some())
            .unwrap_or(false);
        if let Some(renderer) = &self.renderer {
            let renderer = renderer.clone();
            let buffers = self.views[side].buffers.clone();
            let unit = |c: [u8; 3]| c.map(|x| f32::from(x) / 255.0);
            let params = DrawParams {
                view_proj: to_array(&vp.view_proj),
                view: to_array(&vp.view),
                wireframe: self.wireframe,
                background: (unit(TOP), unit(BOTTOM)),
            };
            let callback = egui_glow::CallbackFn::new(move |info, painter| {
                let gl: &glow::Context = painter.gl();
                if let (Ok(mut r), Ok(b)) = (renderer.lock(), buffers.lock()) {
                    if let Err(e) = r.paint(gl, side, &b, &params, &info) {
                        eprintln!("faceret viewer: drawing failed: {e}");
                    }
                }
            });
            painter.add(egui::PaintCallback {
                rect,
                callback: Arc::new(callback),
            });
        } else {
            let mut bg = egui::Mesh::default();
            let top = Color32::from_rgb(TOP[0], TOP[1], TOP[2]);
            let bottom = Color32::from_rgb(BOTTOM[0], BOTTOM[1], BOTTOM[2]);
            bg.colored_vertex(rect.left_top(), top);
            bg.colored_vertex(rect.right_top(), top);
            bg.colored_vertex(rect.right_bottom(), bottom);
            bg.colored_vertex(rect.left_bottom(), bottom);
            bg.add_triangle(0, 1, 2);
            bg.add_triangle(0, 2, 3);
            painter.add(Shape::mesh(bg));
        }

        // Title.
        let (title, subtitle) = if side == LEFT {
            (
                "SOURCE".to_string(),
                self.session
                    .source
                    .as_ref()
                    .map_or("drop or open a source animation".into(), |t| {
                        format!("{} · {} vertices", t.label, t.vertex_count())
                    }),
            )
        } else {
            (
                "TARGET".to_string(),
                match self.session.right_track() {
                    Some(t) => format!(
                        "{} · {} vertices",
                        self.session.right_label(),
                        t.vertex_count()
                    ),
                    None => self.session.right_label(),
                },
            )
        };
        let mut y = rect.top() + 8.0;
        painter.text(
            Pos2::new(rect.left() + 12.0, y),
            Align2::LEFT_TOP,
            title,
            FontId::proportional(15.0),
            Color32::from_rgb(235, 238, 245),
        );
        y += 20.0;
        painter.text(
            Pos2::new(rect.left() + 12.0, y),
            Align2::LEFT_TOP,
            subtitle,
            FontId::proportional(12.5),
            Color32::from_gray(185),
        );
        y += 18.0;
        let editing_here = self
            .editor
            .as_ref()
            .is_some_and(|e| e.right == (side == RIGHT));
        if editing_here {
            painter.text(
                Pos2::new(rect.left() + 12.0, y),
                Align2::LEFT_TOP,
                "rest pose · landmark editor",
                FontId::proportional(12.5),
                Color32::from_rgb(255, 214, 90),
            );
            y += 18.0;
        }
        let mut notes: Vec<(String, Color32)> = Vec::new();
        if side == RIGHT {
            if let Some(e) = &self.views[RIGHT].error {
                notes.push((format!("engine: {e}"), Color32::from_rgb(255, 130, 120)));
            }
            if let (Some(e), true) = (&self.session.engine_error, self.session.bundle.is_some()) {
                notes.push((
                    format!("engine not running: {e}"),
                    Color32::from_rgb(255, 190, 120),
                ));
            }
        }
        if let Some(e) = &self.gl_error {
            notes.push((e.clone(), Color32::from_rgb(255, 130, 120)));
        }
        for (n, c) in notes {
            painter.text(
                Pos2::new(rect.left() + 12.0, y),
                Align2::LEFT_TOP,
                n,
                FontId::proportional(12.0),
                c,
            );
            y += 16.0;
        }

        if !has_mesh {
            painter.text(
                rect.center(),
                Align2::CENTER_CENTER,
                if side == LEFT {
                    "no source yet\nFile > Open... or drop a file here"
                } else {
                    "no target yet\nopen a retargeted output (--target), a bundle (--model)\nor a ground truth (--gt)"
                },
                FontId::proportional(16.0),
                Color32::from_gray(160),
            );
        }

        if side == RIGHT && self.heatmap && self.session.heatmap_status().is_ok() {
            self.legend(&painter, rect);
        }

        self.landmarks_overlay(&painter, rect, side, &vp, &response);
        self.view_input(ui, rect, side, &vp, &response);
    }

    fn legend(&mut self, painter: &egui::Painter, rect: Rect) {
        let bar = Rect::from_min_size(
            Pos2::new(rect.right() - 58.0, rect.top() + 64.0),
            Vec2::new(16.0, (rect.height() * 0.42).clamp(100.0, 260.0)),
        );
        let mut mesh = egui::Mesh::default();
        let steps = 24;
        for s in 0..=steps {
            let t = s as f32 / steps as f32;
            let y = bar.bottom() - t * bar.height();
            let c = heat_color(t);
            let col = Color32::from_rgb(
                (c[0] * 255.0) as u8,
                (c[1] * 255.0) as u8,
                (c[2] * 255.0) as u8,
            );
            mesh.colored_vertex(Pos2::new(bar.left(), y), col);
            mesh.colored_vertex(Pos2::new(bar.right(), y), col);
            if s > 0 {
                let i = 2 * s as u32;
                mesh.add_triangle(i - 2, i - 1, i + 1);
                mesh.add_triangle(i - 2, i + 1, i);
            }
        }
        painter.add(Shape::mesh(mesh));
        painter.rect_stroke(
            bar,
            0.0,
            Stroke::new(1.0, Color32::from_gray(200)),
            egui::StrokeKind::Outside,
        );
        for k in 0..=4 {
            let t = k as f32 / 4.0;
            let y = bar.bottom() - t * bar.height();
            painter.line_segment(
                [Pos2::new(bar.left() - 4.0, y), Pos2::new(bar.left(), y)],
                Stroke::new(1.0, Color32::from_gray(200)),
            );
            painter.text(
                Pos2::new(bar.left() - 6.0, y),
                Align2::RIGHT_CENTER,
                format!("{:.2}", t * self.heat_max_mm),
                FontId::monospace(11.0),
                Color32::from_gray(220),
            );
        }
        painter.text(
            Pos2::new(bar.right(), bar.top() - 8.0),
            Align2::RIGHT_BOTTOM,
            "error (mm)",
            FontId::proportional(12.0),
            Color32::from_gray(230),
        );
        if let Some(s) = self.error_stats {
            painter.text(
                Pos2::new(bar.right(), bar.bottom() + 10.0),
                Align2::RIGHT_TOP,
                format!("mean {:.2}\nmax  {:.2}", s.mean, s.max),
                FontId::monospace(11.5),
                Color32::from_gray(230),
            );
        }
    }

    /// The landmarks to draw on a view: (landmark number, vertex) pairs.
    fn view_landmarks(&self, side: usize) -> Vec<(usize, u32)> {
        if let Some(ed) = self.editor.as_ref().filter(|e| e.right == (side == RIGHT)) {
            let mut v: Vec<(usize, u32)> = ed
                .editor
                .slots()
                .iter()
                .enumerate()
                .filter_map(|(i, s)| s.map(|v| (i, v)))
                .collect();
            if let Some(d) = &ed.derived {
                v.extend(d.iter().enumerate().map(|(i, &x)| (68 + i, x)));
            }
            return v;
        }
        if !self.show_landmarks {
            return Vec::new();
        }
        self.session
            .landmarks_for(side == RIGHT)
            .map(|l| l.indices.iter().copied().enumerate().collect())
            .unwrap_or_default()
    }

    fn landmarks_overlay(
        &mut self,
        painter: &egui::Painter,
        rect: Rect,
        side: usize,
        vp: &ViewProjection,
        response: &egui::Response,
    ) {
        let marks = self.view_landmarks(side);
        if marks.is_empty() {
            return;
        }
        let projected: Vec<Option<ScreenPoint>> = {
            let Ok(buf) = self.views[side].buffers.lock() else {
                return;
            };
            marks
                .iter()
                .map(|&(_, v)| {
                    let p = *buf.positions.get(v as usize)?;
                    let n = *buf.normals.get(v as usize)?;
                    vp.faces_camera(p, n).then(|| vp.project(p)).flatten()
                })
                .collect()
        };
        let editing = self
            .editor
            .as_ref()
            .filter(|e| e.right == (side == RIGHT))
            .map(|e| e.editor.current());
        let hover = response.hover_pos().and_then(|p| {
            nearest_on_screen(
                &projected,
                p.x - rect.left(),
                p.y - rect.top(),
                HOVER_RADIUS,
            )
        });
        for (k, (&(number, _), p)) in marks.iter().zip(&projected).enumerate() {
            let Some(p) = p else { continue };
            let pos = Pos2::new(rect.left() + p.x, rect.top() + p.y);
            let extra = number >= 68;
            let (fill, r) = if editing == Some(number) {
                (Color32::from_rgb(255, 214, 90), 5.5)
            } else if extra {
                (Color32::from_rgb(90, 220, 235), 3.2)
            } else {
                (Color32::from_rgb(255, 120, 70), 3.5)
            };
            let r = if hover == Some(k) { r + 2.0 } else { r };
            painter.circle(
                pos,
                r,
                fill,
                Stroke::new(1.0, Color32::from_black_alpha(200)),
            );
        }
        if let Some(k) = hover {
            let (number, vertex) = marks[k];
            if let Some(p) = projected[k] {
                let pos = Pos2::new(rect.left() + p.x, rect.top() + p.y);
                let text = format!(
                    "{number}: {}  (vertex {vertex})",
                    reference::landmark_name(number)
                );
                let galley =
                    painter.layout_no_wrap(text, FontId::proportional(13.0), Color32::WHITE);
                let at = pos + Vec2::new(12.0, -22.0);
                let bg = Rect::from_min_size(at, galley.size()).expand(4.0);
                painter.rect_filled(bg, 4.0, Color32::from_black_alpha(210));
                painter.galley(at, galley, Color32::WHITE);
            }
        }
    }

    /// The editable landmark (0..68) drawn within the hover radius of (`x`, `y`) in a view.
    fn editable_landmark_at(
        &self,
        side: usize,
        vp: &ViewProjection,
        x: f32,
        y: f32,
    ) -> Option<usize> {
        let marks = self.view_landmarks(side);
        let buf = self.views[side].buffers.lock().ok()?;
        let projected: Vec<Option<ScreenPoint>> = marks
            .iter()
            .map(|&(n, v)| {
                if n >= 68 {
                    return None;
                }
                let p = *buf.positions.get(v as usize)?;
                let normal = *buf.normals.get(v as usize)?;
                vp.faces_camera(p, normal).then(|| vp.project(p)).flatten()
            })
            .collect();
        nearest_on_screen(&projected, x, y, HOVER_RADIUS).map(|k| marks[k].0)
    }

    fn view_input(
        &mut self,
        ui: &egui::Ui,
        rect: Rect,
        side: usize,
        vp: &ViewProjection,
        response: &egui::Response,
    ) {
        let editing_here = self
            .editor
            .as_ref()
            .is_some_and(|e| e.right == (side == RIGHT));
        let local = |p: Pos2| (p.x - rect.left(), p.y - rect.top());
        let pick = |this: &Self, p: Pos2| -> Option<u32> {
            let buf = this.views[side].buffers.lock().ok()?;
            let topo = buf.topology.as_ref()?;
            let (x, y) = local(p);
            pick_vertex(&buf.positions, &topo.triangles, &vp.ray(x, y)).map(|h| h.vertex)
        };
        if editing_here {
            // Start dragging a landmark that was under the cursor when the button went down.
            if response.drag_started_by(PointerButton::Primary) {
                let origin = ui.input(|i| i.pointer.press_origin());
                if let Some(p) = origin.or(response.interact_pointer_pos()) {
                    let (x, y) = local(p);
                    if let Some(n) = self.editable_landmark_at(side, vp, x, y) {
                        if let Some(ed) = &mut self.editor {
                            ed.dragging = Some((n, None));
                        }
                    }
                }
            }
            let dragging = self.editor.as_ref().and_then(|e| e.dragging);
            if let Some((landmark, _)) = dragging {
                let target = response.interact_pointer_pos().and_then(|p| pick(self, p));
                if let (Some(ed), Some(v)) = (&mut self.editor, target) {
                    ed.dragging = Some((landmark, Some(v)));
                }
                if let Some(v) = self
                    .editor
                    .as_ref()
                    .and_then(|e| e.dragging)
                    .and_then(|d| d.1)
                {
                    let buf = self.views[side].buffers.lock().expect("view buffers");
                    if let Some(s) = buf.positions.get(v as usize).and_then(|&q| vp.project(q)) {
                        ui.painter_at(rect).circle_stroke(
                            Pos2::new(rect.left() + s.x, rect.top() + s.y),
                            7.0,
                            Stroke::new(2.0, Color32::from_rgb(255, 214, 90)),
                        );
                    }
                }
                if response.drag_stopped() {
                    let mut ed = self.editor.take().expect("editing");
                    if let Some((landmark, Some(v))) = ed.dragging.take() {
                        if let Err(e) = ed.editor.move_to(landmark, v) {
                            self.say(e.to_string(), true);
                        }
                    }
                    self.refresh_derived(&mut ed);
                    self.editor = Some(ed);
                }
                return;
            }
            if response.clicked_by(PointerButton::Primary) {
                // A click on a landmark selects it; anywhere else places the current one.
                let at = response.interact_pointer_pos();
                let on_mark = at.and_then(|p| {
                    let (x, y) = local(p);
                    self.editable_landmark_at(side, vp, x, y)
                });
                if let Some(n) = on_mark {
                    if let Some(ed) = &mut self.editor {
                        let _ = ed.editor.select(n);
                    }
                    return;
                }
                if let Some(v) = at.and_then(|p| pick(self, p)) {
                    let mut ed = self.editor.take().expect("editing");
                    match ed.editor.place(v) {
                        Ok(()) => {}
                        Err(e) => self.say(e.to_string(), true),
                    }
                    self.refresh_derived(&mut ed);
                    self.editor = Some(ed);
                }
                return;
            }
        }
        let shift = ui.input(|i| i.modifiers.shift);
        let d = response.drag_delta();
        if response.dragged_by(PointerButton::Primary) && !shift {
            self.camera.orbit(d.x, d.y);
        } else if response.dragged_by(PointerButton::Secondary)
            || response.dragged_by(PointerButton::Middle)
            || (response.dragged_by(PointerButton::Primary) && shift)
        {
            self.camera.pan_by(d.x, d.y, rect.height());
        }
        if response.hovered() {
            let (scroll, zoom) = ui.input(|i| (i.smooth_scroll_delta.y, i.zoom_delta()));
            if scroll != 0.0 {
                self.camera.zoom_by((-scroll * 0.0025).exp());
            }
            if zoom != 1.0 {
                self.camera.zoom_by(1.0 / zoom);
            }
        }
        if response.double_clicked() {
            self.camera.reset();
        }
    }

    // -------------------------------------------------------------------------------- runs

    /// Screenshot automation: go to each frame, let it settle, capture, write a PNG.
    fn drive_screenshots(&mut self, ctx: &egui::Context) {
        let Some(shots) = &mut self.shots else {
            return;
        };
        ctx.request_repaint();
        if let Some((path, rx)) = &shots.pending {
            match rx.try_recv() {
                Ok(image) => {
                    let path = path.clone();
                    shots.pending = None;
                    match save_png(&path, &image) {
                        Ok(()) => {
                            println!(
                                "screenshot: {} ({}x{})",
                                path.display(),
                                image.size[0],
                                image.size[1]
                            );
                            shots.written.push(path);
                        }
                        Err(e) => {
                            self.finish(Err(format!("{}: {e}", path.display())), ctx);
                            return;
                        }
                    }
                }
                Err(mpsc::TryRecvError::Empty) => {
                    shots.waited += 1;
                    if shots.waited > 600 {
                        self.finish(Err("the screenshot never arrived".into()), ctx);
                    }
                    return;
                }
                Err(mpsc::TryRecvError::Disconnected) => {
                    self.finish(Err("the screenshot was dropped".into()), ctx);
                    return;
                }
            }
        }
        let Some((frame, path)) = shots.queue.front().cloned() else {
            let n = shots.written.len();
            self.finish(Ok(format!("{n} screenshot(s) written")), ctx);
            return;
        };
        if self.timeline.frame() != frame.min(self.timeline.last_frame()) || self.timeline.playing {
            self.timeline.playing = false;
            self.timeline.set_frame(frame);
            shots.settle = 0;
            return;
        }
        shots.settle += 1;
        if shots.settle < 4 {
            return;
        }
        let (tx, rx) = mpsc::channel();
        ctx.send_viewport_cmd(egui::ViewportCommand::Screenshot(
            egui::ScreenshotCallback::new(move |image| {
                let _ = tx.send(image);
            }),
        ));
        shots.queue.pop_front();
        shots.pending = Some((path, rx));
        shots.waited = 0;
        shots.settle = 0;
    }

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

    fn drive_bench(&mut self, ctx: &egui::Context, frame: &eframe::Frame, update_ms: f64) {
        let Some(b) = &mut self.bench else {
            return;
        };
        ctx.request_repaint();
        let now = Instant::now();
        b.seen += 1;
        if b.seen > b.warmup {
            if let Some(last) = b.last {
                b.intervals
                    .push(now.duration_since(last).as_secs_f64() * 1e3);
                if let Some(cpu) = frame.info().cpu_usage {
                    b.cpu.push(f64::from(cpu) * 1e3);
                }
                b.update.push(update_ms);
            }
        }
        b.last = Some(now);
        // One animation frame per drawn frame: every frame recomputes both views.
        self.timeline.playing = false;
        self.timeline.step(1);
        if b.intervals.len() >= b.frames {
            let report = bench_report(b, &self.session, ctx);
            println!("{report}");
            self.finish(Ok(report), ctx);
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Icon {
    First,
    Prev,
    Play,
    Pause,
    Next,
    Last,
}

/// A button with a drawn transport icon (the default fonts have no such glyphs).
fn icon_button(ui: &mut egui::Ui, icon: Icon, hover: &str) -> egui::Response {
    let wide = matches!(icon, Icon::Play | Icon::Pause);
    let size = Vec2::new(if wide { 36.0 } else { 28.0 }, 22.0);
    let (rect, response) = ui.allocate_exact_size(size, Sense::click());
    let visuals = ui.style().interact(&response);
    let painter = ui.painter();
    painter.rect(
        rect,
        4.0,
        visuals.weak_bg_fill,
        visuals.bg_stroke,
        egui::StrokeKind::Inside,
    );
    let c = visuals.fg_stroke.color;
    let m = rect.center();
    let tri = |tip_right: bool, x0: f32, x1: f32| {
        let (a, b) = if tip_right { (x0, x1) } else { (x1, x0) };
        Shape::convex_polygon(
            vec![
                Pos2::new(m.x + a, m.y - 5.5),
                Pos2::new(m.x + b, m.y),
                Pos2::new(m.x + a, m.y + 5.5),
            ],
            c,
            Stroke::NONE,
        )
    };
    let bar = |x: f32, w: f32| {
        Shape::rect_filled(
            Rect::from_min_size(Pos2::new(m.x + x, m.y - 5.5), Vec2::new(w, 11.0)),
            0.0,
            c,
        )
    };
    let shapes = match icon {
        Icon::Play => vec![tri(true, -4.5, 6.0)],
        Icon::Pause => vec![bar(-5.0, 3.5), bar(1.5, 3.5)],
        Icon::Prev => vec![tri(false, -3.5, 4.5)],
        Icon::Next => vec![tri(true, -4.5, 3.5)],
        Icon::First => vec![bar(-6.0, 2.0), tri(false, -3.5, 5.5)],
        Icon::Last => vec![tri(true, -5.5, 3.5), bar(4.0, 2.0)],
    };
    painter.extend(shapes);
    response.on_hover_text(hover)
}

fn bench_report(b: &Bench, session: &Session, ctx: &egui::Context) -> String {
    let f = |s: Option<Summary>| {
        s.map_or("n/a".into(), |s| {
            format!(
                "median {:.2} ms, p95 {:.2} ms, worst {:.2} ms",
                s.median, s.p95, s.worst
            )
        })
    };
    let size = ctx.content_rect().size() * ctx.pixels_per_point();
    let mesh = |t: Option<&crate::scene::Track>| {
        t.map_or("-".into(), |t| {
            format!(
                "{} vertices / {} triangles",
                t.vertex_count(),
                t.rig().triangle_count()
            )
        })
    };
    format!(
        "bench: {} frames drawn (after {} warm-up), window {:.0}x{:.0} px\n  source {}\n  target {}\n  frame time (between frames): {}\n  cpu per frame (eframe: ui + paint): {}\n  view update (sample + normals + colours, both views): {}",
        b.intervals.len(),
        b.warmup,
        size.x,
        size.y,
        mesh(session.source.as_ref()),
        mesh(session.right_track()),
        f(Summary::of(b.intervals.iter().copied())),
        f(Summary::of(b.cpu.iter().copied())),
        f(Summary::of(b.update.iter().copied())),
    )
}

fn to_array(m: &nalgebra::Matrix4<f32>) -> [f32; 16] {
    let mut a = [0.0; 16];
    a.copy_from_slice(m.as_slice());
    a
}

/// Writes an RGBA PNG atomically.
pub fn save_png(path: &Path, image: &egui::ColorImage) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, image.size[0] as u32, image.size[1] as u32);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::High);
        let mut w = enc.write_header()?;
        w.write_image_data(image.as_raw())?;
    }
    faceret::io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Where the editor saves by default: beside the landmark file it started from (`.edited`),
/// else `MESH_landmarks.json` beside the mesh, never over an input.
fn default_save_path(landmarks: Option<&Path>, mesh: Option<&Path>, inputs: &[PathBuf]) -> String {
    let candidate = match (landmarks, mesh) {
        (Some(l), _) => l.with_extension("edited.json"),
        (None, Some(m)) => m.with_file_name(format!(
            "{}_landmarks.json",
            m.file_stem().map_or("mesh".into(), |s| s.to_string_lossy())
        )),
        (None, None) => PathBuf::from("landmarks.json"),
    };
    let candidate = if inputs
        .iter()
        .any(|i| crate::editor::same_file(i, &candidate))
    {
        candidate.with_extension("edited.json")
    } else {
        candidate
    };
    candidate.display().to_string()
}

/// The reference picture: the numbering of the 68 points, placed ones filled, the current one
/// highlighted, the 20 derived ones as small squares. Returns a clicked landmark.
fn reference_picture(ui: &mut egui::Ui, ed: &EditorUi) -> Option<usize> {
    let w = ui.available_width();
    let h = w * 0.92;
    let (rect, response) = ui.allocate_exact_size(Vec2::new(w, h), Sense::click());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 6.0, Color32::from_rgb(238, 236, 230));
    let pts = reference::layout88();
    // u ∈ [-1, 1], v ∈ [-1, 0.8] (the forehead points): map with a margin.
    let (u0, u1, v0, v1) = (-1.16, 1.16, -1.06, 0.86);
    let sx = rect.width() / (u1 - u0) as f32;
    let sy = rect.height() / (v1 - v0) as f32;
    let s = sx.min(sy);
    let cx = rect.center().x;
    let cy = rect.center().y;
    let mid_v = 0.5 * (v0 + v1);
    let to_screen = |p: [f64; 2]| Pos2::new(cx + p[0] as f32 * s, cy - (p[1] - mid_v) as f32 * s);
    let screen: Vec<Pos2> = pts.iter().map(|&p| to_screen(p)).collect();
    let line = Stroke::new(1.2, Color32::from_gray(150));
    // Forehead arc closing the jaw line.
    let arc: Vec<Pos2> = (0..=24)
        .map(|k| {
            let a = (174.0 - 168.0 * k as f64 / 24.0).to_radians();
            to_screen([0.965 * a.cos(), 0.1 + 0.55 * a.sin()])
        })
        .collect();
    painter.add(Shape::line(arc, Stroke::new(1.0, Color32::from_gray(190))));
    for &(a, b, closed) in &reference::CONTOURS {
        let mut poly: Vec<Pos2> = screen[a..=b].to_vec();
        if closed {
            poly.push(screen[a]);
        }
        painter.add(Shape::line(poly, line));
    }
    let current = ed.editor.current();
    let hover = response.hover_pos().and_then(|p| {
        let proj: Vec<Option<ScreenPoint>> = screen
            .iter()
            .map(|q| {
                Some(ScreenPoint {
                    x: q.x,
                    y: q.y,
                    depth: 0.0,
                })
            })
            .collect();
        nearest_on_screen(&proj, p.x, p.y, 8.0)
    });
    for (i, &q) in screen.iter().enumerate() {
        if i >= 68 {
            let c = if ed.derived.is_some() {
                Color32::from_rgb(20, 150, 170)
            } else {
                Color32::from_gray(175)
            };
            painter.rect_filled(Rect::from_center_size(q, Vec2::splat(4.5)), 0.0, c);
            continue;
        }
        let placed = ed.editor.slots()[i].is_some();
        if i == current {
            painter.circle(
                q,
                6.0,
                Color32::from_rgb(255, 196, 40),
                Stroke::new(1.5, Color32::BLACK),
            );
        } else if placed {
            painter.circle_filled(q, 3.2, Color32::from_rgb(225, 85, 45));
        } else {
            painter.circle_stroke(q, 3.0, Stroke::new(1.2, Color32::from_gray(90)));
        }
    }
    let label = |i: usize, color: Color32| {
        let q = screen[i];
        let offset = if pts[i][0] < -0.02 {
            Vec2::new(-7.0, 0.0)
        } else if pts[i][0] > 0.02 {
            Vec2::new(7.0, 0.0)
        } else {
            Vec2::new(8.0, 0.0)
        };
        let align = if offset.x < 0.0 {
            Align2::RIGHT_CENTER
        } else {
            Align2::LEFT_CENTER
        };
        painter.text(
            q + offset,
            align,
            i.to_string(),
            FontId::proportional(10.0),
            color,
        );
    };
    for i in [
        0, 8, 16, 17, 21, 22, 26, 27, 30, 31, 35, 36, 39, 42, 45, 48, 54,
    ] {
        if i != current {
            label(i, Color32::from_gray(70));
        }
    }
    label(current, Color32::BLACK);
    if let Some(i) = hover {
        let name = reference::landmark_name(i);
        response
            .clone()
            .on_hover_text_at_pointer(format!("{i}: {name}"));
    }
    if response.clicked() {
        return hover.filter(|&i| i < 68);
    }
    None
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        let now = Instant::now();
        // Wall-clock time since the last pass drives playback (egui's stable_dt is smoothed
        // and runs slow when frames are slow); a long gap (idle while paused) counts little.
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

        self.handle_drops(&ctx);
        self.shortcuts(&ctx);
        if self.bench.is_none() && self.shots.is_none() {
            self.timeline.advance(dt.min(0.25));
        }
        self.drive_screenshots(&ctx);
        let t0 = Instant::now();
        if self.update_views() {
            self.update_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        let update_ms = t0.elapsed().as_secs_f64() * 1e3;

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_save_paths_never_name_an_input() {
        let inputs = vec![
            PathBuf::from("m/source_landmarks.json"),
            PathBuf::from("m/a.glb"),
        ];
        assert_eq!(
            default_save_path(Some(Path::new("m/source_landmarks.json")), None, &inputs),
            "m/source_landmarks.edited.json"
        );
        assert_eq!(
            default_save_path(None, Some(Path::new("m/a.glb")), &inputs),
            "m/a_landmarks.json"
        );
        let inputs = vec![PathBuf::from("m/a_landmarks.json")];
        assert_eq!(
            default_save_path(None, Some(Path::new("m/a.glb")), &inputs),
            "m/a_landmarks.edited.json"
        );
    }

    #[test]
    fn png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.png");
        let mut img = egui::ColorImage::filled([3, 2], Color32::from_rgb(10, 20, 30));
        img.pixels[4] = Color32::from_rgb(200, 100, 50);
        save_png(&path, &img).unwrap();
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (3, 2));
        assert_eq!(&buf[16..20], &[200, 100, 50, 255]);
    }
}
