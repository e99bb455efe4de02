//! The two 3D views: their buffers (recomputed only when the frame or a setting changed),
//! the layout side by side, and what each draws — the mesh through the OpenGL callback (or a
//! plain background without OpenGL), the title and notes, a hint while empty, and the
//! heatmap's legend. The landmarks on top are in `landmarks`, the mouse in `input`.

use std::sync::{Arc, Mutex};

use eframe::egui::{self, Align2, Color32, FontId, Pos2, Rect, Sense, Shape, Stroke, Vec2};
use eframe::{egui_glow, glow};

use super::{ViewerApp, LEFT, RIGHT};
use crate::camera::{Bounds, ViewProjection};
use crate::render::{DrawParams, SharedBuffers, ViewBuffers};
use crate::session::Coloring;
use crate::shading::{heat_color, nice_ceiling};

/// The background gradient of a view, top and bottom (drawn by the GL callback: an egui mesh
/// over the whole view costs a blended full-view pass on software OpenGL).
const TOP: [u8; 3] = [58, 63, 74];
const BOTTOM: [u8; 3] = [22, 24, 29];

/// What a view's buffers were computed for: they are recomputed when it changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ViewKey {
    session: u64,
    frame: usize,
    rest: bool,
    regions: bool,
    heatmap: bool,
    heat_max: u32,
}

/// One view: its buffers (shared with the GL callback), what they show and their bounds.
pub(super) struct ViewState {
    pub(super) buffers: SharedBuffers,
    key: Option<ViewKey>,
    bounds: Bounds,
    /// The topology the bounds were computed for.
    bounds_of: u64,
    /// Why the right view could not be computed (the engine failed).
    error: Option<String>,
}

impl ViewState {
    pub(super) fn new() -> Self {
        ViewState {
            buffers: Arc::new(Mutex::new(ViewBuffers::default())),
            key: None,
            bounds: Bounds::of(&[]),
            bounds_of: 0,
            error: None,
        }
    }
}

impl ViewerApp {
    /// Makes both views recompute on the next pass.
    pub(super) fn invalidate_views(&mut self) {
        for v in &mut self.views {
            v.key = None;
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
    pub(super) fn update_views(&mut self) -> bool {
        self.rescale_heat();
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
            self.update_left(left_key, &coloring);
        }
        if right_changed {
            self.update_right(right_key, &coloring);
        }
        self.refresh_bounds();
        left_changed || right_changed
    }

    /// Fits the heatmap's scale to the animation's largest error once per loaded content.
    fn rescale_heat(&mut self) {
        if self.heatmap && self.heat_scaled_for != Some(self.session.version) {
            if let Some(worst) = self.session.error_scale(32) {
                self.heat_max_mm = nice_ceiling(worst.max(1e-3));
            }
            self.heat_scaled_for = Some(self.session.version);
        }
    }

    fn update_left(&mut self, key: ViewKey, coloring: &Coloring) {
        let mut buf = self.views[LEFT].buffers.lock().expect("view buffers");
        self.session
            .compute_left(key.frame, key.rest, coloring, &mut buf);
        self.views[LEFT].key = Some(key);
    }

    /// The right view from the left one's positions (the engine retargets them); its error
    /// against the ground truth, or why it could not be computed.
    fn update_right(&mut self, key: ViewKey, coloring: &Coloring) {
        let left = self.views[LEFT].buffers.lock().expect("view buffers");
        let mut right = self.views[RIGHT].buffers.lock().expect("view buffers");
        match self
            .session
            .compute_right(key.frame, key.rest, &left.positions, coloring, &mut right)
        {
            Ok(stats) => {
                self.error_stats = stats;
                self.views[RIGHT].error = None;
            }
            Err(e) => {
                self.error_stats = None;
                self.views[RIGHT].error = Some(format!("{e:#}"));
            }
        }
        self.views[RIGHT].key = Some(key);
    }

    /// The bounds the cameras frame, recomputed when a view's mesh changed.
    fn refresh_bounds(&mut self) {
        for v in &mut self.views {
            let buf = v.buffers.lock().expect("view buffers");
            let id = buf.topology.as_ref().map_or(0, |t| t.id);
            if id != v.bounds_of {
                v.bounds = Bounds::of(&buf.positions);
                v.bounds_of = id;
            }
        }
    }

    /// The two views side by side, and the drop overlay over both.
    pub(super) fn views_ui(&mut self, ui: &mut egui::Ui) {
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

    fn view_ui(&mut self, ui: &mut egui::Ui, rect: Rect, side: usize) {
        let id = ui.scope_id().with(("view", side));
        let response = ui.interact(rect, id, Sense::click_and_drag());
        let painter = ui.painter_at(rect);
        let vp = self
            .camera
            .view_projection(&self.views[side].bounds, rect.width(), rect.height());
        let has_mesh = self.views[side]
            .buffers
            .lock()
            .map(|b| b.topology.is_some())
            .unwrap_or(false);
        self.paint_mesh(&painter, rect, side, &vp);
        let y = self.view_titles(&painter, rect, side);
        self.view_notes(&painter, rect, side, y);
        if !has_mesh {
            empty_hint(&painter, rect, side);
        }
        if side == RIGHT && self.heatmap && self.session.heatmap_status().is_ok() {
            self.legend(&painter, rect);
        }
        self.landmarks_overlay(&painter, rect, side, &vp, &response);
        self.view_input(ui, rect, side, &vp, &response);
    }

    /// The background and the mesh: an OpenGL callback, or a plain gradient without OpenGL.
    fn paint_mesh(&self, painter: &egui::Painter, rect: Rect, side: usize, vp: &ViewProjection) {
        let Some(renderer) = &self.renderer else {
            painter.add(gradient(rect));
            return;
        };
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
    }

    /// SOURCE / TARGET, what is shown, and the editor's note; returns where the next line goes.
    fn view_titles(&self, painter: &egui::Painter, rect: Rect, side: usize) -> f32 {
        let (title, subtitle) = if side == LEFT {
            ("SOURCE", self.left_subtitle())
        } else {
            ("TARGET", self.right_subtitle())
        };
        let x = rect.left() + 12.0;
        let mut y = rect.top() + 8.0;
        painter.text(
            Pos2::new(x, y),
            Align2::LEFT_TOP,
            title,
            FontId::proportional(15.0),
            Color32::from_rgb(235, 238, 245),
        );
        y += 20.0;
        painter.text(
            Pos2::new(x, y),
            Align2::LEFT_TOP,
            subtitle,
            FontId::proportional(12.5),
            Color32::from_gray(185),
        );
        y += 18.0;
        if self.editor_on(side).is_some() {
            painter.text(
                Pos2::new(x, y),
                Align2::LEFT_TOP,
                "rest pose · landmark editor",
                FontId::proportional(12.5),
                Color32::from_rgb(255, 214, 90),
            );
            y += 18.0;
        }
        y
    }

    fn left_subtitle(&self) -> String {
        self.session
            .source
            .as_ref()
            .map_or("drop or open a source animation".into(), |t| {
                format!("{} · {} vertices", t.label, t.vertex_count())
            })
    }

    fn right_subtitle(&self) -> String {
        match self.session.right_track() {
            Some(t) => format!(
                "{} · {} vertices",
                self.session.right_label(),
                t.vertex_count()
            ),
            None => self.session.right_label(),
        }
    }

    /// Problems worth seeing on the view: the engine's, OpenGL's.
    fn view_notes(&self, painter: &egui::Painter, rect: Rect, side: usize, mut y: f32) {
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
    }

    /// The heatmap's colour bar in mm, with the frame's mean and max error under it.
    fn legend(&self, painter: &egui::Painter, rect: Rect) {
        let bar = Rect::from_min_size(
            Pos2::new(rect.right() - 58.0, rect.top() + 64.0),
            Vec2::new(16.0, (rect.height() * 0.42).clamp(100.0, 260.0)),
        );
        painter.add(Shape::mesh(heat_bar(bar)));
        painter.rect_stroke(
            bar,
            0.0,
            Stroke::new(1.0, Color32::from_gray(200)),
            egui::StrokeKind::Outside,
        );
        legend_ticks(painter, bar, self.heat_max_mm);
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
}

/// The view's background without OpenGL: the same gradient as an egui mesh.
fn gradient(rect: Rect) -> Shape {
    let mut bg = egui::Mesh::default();
    let top = Color32::from_rgb(TOP[0], TOP[1], TOP[2]);
    let bottom = Color32::from_rgb(BOTTOM[0], BOTTOM[1], BOTTOM[2]);
    bg.colored_vertex(rect.left_top(), top);
    bg.colored_vertex(rect.right_top(), top);
    bg.colored_vertex(rect.right_bottom(), bottom);
    bg.colored_vertex(rect.left_bottom(), bottom);
    bg.add_triangle(0, 1, 2);
    bg.add_triangle(0, 2, 3);
    Shape::mesh(bg)
}

/// What to open when a view has nothing to show.
fn empty_hint(painter: &egui::Painter, rect: Rect, side: usize) {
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

/// The heatmap's colours from the bottom (0) to the top (the scale's max) of `bar`.
fn heat_bar(bar: Rect) -> egui::Mesh {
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
    mesh
}

/// Five ticks along the bar, labelled in mm up to `max_mm`.
fn legend_ticks(painter: &egui::Painter, bar: Rect, max_mm: f32) {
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
            format!("{:.2}", t * max_mm),
            FontId::monospace(11.0),
            Color32::from_gray(220),
        );
    }
}

fn to_array(m: &nalgebra::Matrix4<f32>) -> [f32; 16] {
    let mut a = [0.0; 16];
    a.copy_from_slice(m.as_slice());
    a
}
