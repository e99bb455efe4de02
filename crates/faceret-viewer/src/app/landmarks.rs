//! The landmarks drawn on a view: the loaded ones (`L`) or the editor's, as dots facing the
//! camera (the 20 derived ones in cyan, the editor's next one large and yellow), with the
//! number and name of the one under the cursor; and which editable landmark is under a point.

use eframe::egui::{self, Color32, FontId, Pos2, Rect, Stroke, Vec2};

use super::{ViewerApp, RIGHT};
use crate::camera::{ScreenPoint, ViewProjection};
use crate::picking::nearest_on_screen;
use crate::reference;

/// Pixels within which the cursor "hovers" a landmark.
pub(super) const HOVER_RADIUS: f32 = 9.0;

impl ViewerApp {
    /// The landmarks to draw on a view: (landmark number, vertex) pairs.
    fn view_landmarks(&self, side: usize) -> Vec<(usize, u32)> {
        if let Some(ed) = self.editor_on(side) {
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

    /// Where `marks` are on the view's screen (None: behind the mesh, facing away, or, with
    /// `editable_only`, one of the 20 derived ones); None when the buffers are unavailable.
    fn project_marks(
        &self,
        side: usize,
        vp: &ViewProjection,
        marks: &[(usize, u32)],
        editable_only: bool,
    ) -> Option<Vec<Option<ScreenPoint>>> {
        let buf = self.views[side].buffers.lock().ok()?;
        let projected = marks
            .iter()
            .map(|&(number, v)| {
                if editable_only && number >= 68 {
                    return None;
                }
                let p = *buf.positions.get(v as usize)?;
                let n = *buf.normals.get(v as usize)?;
                vp.faces_camera(p, n).then(|| vp.project(p)).flatten()
            })
            .collect();
        Some(projected)
    }

    pub(super) fn landmarks_overlay(
        &self,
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
        let Some(projected) = self.project_marks(side, vp, &marks, false) else {
            return;
        };
        let current = self.editor_on(side).map(|e| e.editor.current());
        let hover = response.hover_pos().and_then(|p| {
            nearest_on_screen(
                &projected,
                p.x - rect.left(),
                p.y - rect.top(),
                HOVER_RADIUS,
            )
        });
        let at = |p: &ScreenPoint| Pos2::new(rect.left() + p.x, rect.top() + p.y);
        for (k, (&(number, _), p)) in marks.iter().zip(&projected).enumerate() {
            if let Some(p) = p {
                draw_mark(painter, at(p), number, current, hover == Some(k));
            }
        }
        if let Some(k) = hover {
            if let Some(p) = &projected[k] {
                hover_label(painter, at(p), marks[k]);
            }
        }
    }

    /// The editable landmark (0..68) drawn within the hover radius of (`x`, `y`) in a view.
    pub(super) fn editable_landmark_at(
        &self,
        side: usize,
        vp: &ViewProjection,
        x: f32,
        y: f32,
    ) -> Option<usize> {
        let marks = self.view_landmarks(side);
        let projected = self.project_marks(side, vp, &marks, true)?;
        nearest_on_screen(&projected, x, y, HOVER_RADIUS).map(|k| marks[k].0)
    }
}

/// One landmark's dot: the editor's current one large and yellow, the derived ones (68..87)
/// cyan, the others orange; larger under the cursor.
fn draw_mark(
    painter: &egui::Painter,
    pos: Pos2,
    number: usize,
    current: Option<usize>,
    hovered: bool,
) {
    let (fill, r) = if current == Some(number) {
        (Color32::from_rgb(255, 214, 90), 5.5)
    } else if number >= 68 {
        (Color32::from_rgb(90, 220, 235), 3.2)
    } else {
        (Color32::from_rgb(255, 120, 70), 3.5)
    };
    let r = if hovered { r + 2.0 } else { r };
    painter.circle(
        pos,
        r,
        fill,
        Stroke::new(1.0, Color32::from_black_alpha(200)),
    );
}

/// "N: name (vertex V)" beside the landmark under the cursor.
fn hover_label(painter: &egui::Painter, pos: Pos2, (number, vertex): (usize, u32)) {
    let text = format!(
        "{number}: {}  (vertex {vertex})",
        reference::landmark_name(number)
    );
    let galley = painter.layout_no_wrap(text, FontId::proportional(13.0), Color32::WHITE);
    let at = pos + Vec2::new(12.0, -22.0);
    let bg = Rect::from_min_size(at, galley.size()).expand(4.0);
    painter.rect_filled(bg, 4.0, Color32::from_black_alpha(210));
    painter.galley(at, galley, Color32::WHITE);
}
