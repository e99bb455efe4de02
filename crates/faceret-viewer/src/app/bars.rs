//! The bars around the views: the top bar (File / View / Help menus, the display toggles,
//! the heatmap's scale, what the right view shows, the frame-time readout) and the timeline
//! bar (transport buttons drawn as icons, loop, speed, the frame readout, the scrubber and the
//! status line).

use eframe::egui::{self, Color32, Pos2, Rect, RichText, Sense, Shape, Stroke, Vec2};

use super::ViewerApp;
use crate::session::RightKind;
use crate::timeline::Timeline;

impl ViewerApp {
    pub(super) fn top_bar(&mut self, ui: &mut egui::Ui) {
        egui::Panel::top("menu").show(ui, |ui| {
            egui::MenuBar::new().ui(ui, |ui| {
                self.file_menu(ui);
                self.view_menu(ui);
                self.help_menu(ui);
                ui.separator();
                self.toggles(ui);
                if ui.button("Reset view").clicked() {
                    self.camera.reset();
                }
                self.right_choice(ui);
                ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                    ui.label(RichText::new(self.perf_text()).monospace().size(12.0));
                });
            });
        });
    }

    fn file_menu(&mut self, ui: &mut egui::Ui) {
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
    }

    fn view_menu(&mut self, ui: &mut egui::Ui) {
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
    }

    fn help_menu(&mut self, ui: &mut egui::Ui) {
        ui.menu_button("Help", |ui| {
            if ui.button("Controls").clicked() {
                self.show_help = true;
                ui.close();
            }
        });
    }

    /// Wireframe, landmarks, regions and heatmap (the heatmap only with a ground truth).
    fn toggles(&mut self, ui: &mut egui::Ui) {
        ui.toggle_value(&mut self.wireframe, "Wireframe");
        ui.toggle_value(&mut self.show_landmarks, "Landmarks");
        ui.toggle_value(&mut self.regions, "Regions");
        let heat = self.session.heatmap_status();
        ui.add_enabled_ui(heat.is_ok(), |ui| {
            ui.toggle_value(&mut self.heatmap, "Heatmap")
                .on_disabled_hover_text(heat.clone().err().unwrap_or_default())
                .on_hover_text("per-vertex error of the right view against the ground truth");
        });
        if self.heatmap && heat.is_ok() {
            self.heat_scale(ui);
        }
    }

    /// The top of the heatmap's colour scale, and "auto" to fit it to the animation again.
    fn heat_scale(&mut self, ui: &mut egui::Ui) {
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

    /// What the right view shows, when there is a choice.
    fn right_choice(&mut self, ui: &mut egui::Ui) {
        let options = self.session.right_options();
        if options.len() <= 1 {
            return;
        }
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

    /// The top bar's readout: frame time while playing (or benchmarking), CPU and update time.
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

    pub(super) fn timeline_bar(&mut self, ui: &mut egui::Ui) {
        egui::Panel::bottom("timeline").show(ui, |ui| {
            ui.add_space(4.0);
            ui.horizontal(|ui| {
                let t = &mut self.timeline;
                transport(ui, t);
                speed(ui, t);
                ui.separator();
                readout_and_scrubber(ui, t);
            });
            ui.add_space(2.0);
            self.status_line(ui);
            ui.add_space(2.0);
        });
    }

    /// The last message: errors stay, notes fade after 12 s.
    fn status_line(&self, ui: &mut egui::Ui) {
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
    }
}

/// First, previous, play / pause, next, last, and the loop switch.
fn transport(ui: &mut egui::Ui, t: &mut Timeline) {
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
}

/// The playback speed, 0.1× to 4×.
fn speed(ui: &mut egui::Ui, t: &mut Timeline) {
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
}

/// Frame and time of the current and last frame, then a scrubber over the rest of the bar.
fn readout_and_scrubber(ui: &mut egui::Ui, t: &mut Timeline) {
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
    painter.extend(icon_shapes(icon, rect.center(), visuals.fg_stroke.color));
    response.on_hover_text(hover)
}

/// The icon's triangles and bars around `m`, in colour `c`.
fn icon_shapes(icon: Icon, m: Pos2, c: Color32) -> Vec<Shape> {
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
    match icon {
        Icon::Play => vec![tri(true, -4.5, 6.0)],
        Icon::Pause => vec![bar(-5.0, 3.5), bar(1.5, 3.5)],
        Icon::Prev => vec![tri(false, -3.5, 4.5)],
        Icon::Next => vec![tri(true, -4.5, 3.5)],
        Icon::First => vec![bar(-6.0, 2.0), tri(false, -3.5, 5.5)],
        Icon::Last => vec![tri(true, -5.5, 3.5), bar(4.0, 2.0)],
    }
}
