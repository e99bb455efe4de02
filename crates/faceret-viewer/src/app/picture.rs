//! The landmark editor's reference picture: the ibug numbering of the 68 points on a drawn
//! face outline (placed ones filled, the current one highlighted, the 20 derived ones as small
//! squares), hovered points named, a clicked point chosen as the next one to place.

use eframe::egui::{self, Align2, Color32, FontId, Pos2, Rect, Sense, Shape, Stroke, Vec2};

use crate::camera::ScreenPoint;
use crate::editor::LandmarkEditor;
use crate::picking::nearest_on_screen;
use crate::reference;

/// The landmarks labelled with their number even when they are not the current one.
const LABELLED: [usize; 17] = [
    0, 8, 16, 17, 21, 22, 26, 27, 30, 31, 35, 36, 39, 42, 45, 48, 54,
];

/// Draws the picture of `editor`'s landmarks across the panel's width (the 20 derived ones
/// coloured when they are `derived` already); returns a clicked landmark (0..68).
pub(super) fn reference_picture(
    ui: &mut egui::Ui,
    editor: &LandmarkEditor,
    derived: bool,
) -> Option<usize> {
    let w = ui.available_width();
    let h = w * 0.92;
    let (rect, response) = ui.allocate_exact_size(Vec2::new(w, h), Sense::click());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 6.0, Color32::from_rgb(238, 236, 230));
    let pts = reference::layout88();
    let to_screen = layout_to_screen(rect);
    let screen: Vec<Pos2> = pts.iter().map(|&p| to_screen(p)).collect();
    outline(&painter, &screen, &to_screen);
    let current = editor.current();
    let hover = response.hover_pos().and_then(|p| nearest_point(&screen, p));
    points(&painter, &screen, editor, derived);
    labels(&painter, &screen, &pts, current);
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

/// The picture's coordinates (u ∈ [-1, 1], v ∈ [-1, 0.8], the forehead points highest) into
/// `rect`, with a margin, keeping the aspect.
fn layout_to_screen(rect: Rect) -> impl Fn([f64; 2]) -> Pos2 {
    let (u0, u1, v0, v1) = (-1.16, 1.16, -1.06, 0.86);
    let sx = rect.width() / (u1 - u0) as f32;
    let sy = rect.height() / (v1 - v0) as f32;
    let s = sx.min(sy);
    let cx = rect.center().x;
    let cy = rect.center().y;
    let mid_v = 0.5 * (v0 + v1);
    move |p: [f64; 2]| Pos2::new(cx + p[0] as f32 * s, cy - (p[1] - mid_v) as f32 * s)
}

/// The forehead arc closing the jaw line, and the contours of the features.
fn outline(painter: &egui::Painter, screen: &[Pos2], to_screen: &dyn Fn([f64; 2]) -> Pos2) {
    let line = Stroke::new(1.2, Color32::from_gray(150));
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
}

/// The point within 8 px of `p`.
fn nearest_point(screen: &[Pos2], p: Pos2) -> Option<usize> {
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
}

/// The 68 points (current, placed, open) and the 20 derived ones.
fn points(painter: &egui::Painter, screen: &[Pos2], editor: &LandmarkEditor, derived: bool) {
    let current = editor.current();
    for (i, &q) in screen.iter().enumerate() {
        if i >= 68 {
            let c = if derived {
                Color32::from_rgb(20, 150, 170)
            } else {
                Color32::from_gray(175)
            };
            painter.rect_filled(Rect::from_center_size(q, Vec2::splat(4.5)), 0.0, c);
            continue;
        }
        let placed = editor.slots()[i].is_some();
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
}

/// The numbers of [`LABELLED`] in grey and of the current landmark in black, outward.
fn labels(painter: &egui::Painter, screen: &[Pos2], pts: &[[f64; 2]], current: usize) {
    let label = |i: usize, color: Color32| {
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
            screen[i] + offset,
            align,
            i.to_string(),
            FontId::proportional(10.0),
            color,
        );
    };
    for i in LABELLED {
        if i != current {
            label(i, Color32::from_gray(70));
        }
    }
    label(current, Color32::BLACK);
}
