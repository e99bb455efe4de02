//! Input: the keyboard shortcuts, and the mouse in a view — orbit, pan, zoom and reset for
//! the linked cameras, and in the landmark editor clicks that place or choose a landmark and
//! drags that move one.

use eframe::egui::{self, Color32, Key, PointerButton, Pos2, Rect, Stroke};

use super::ViewerApp;
use crate::camera::ViewProjection;
use crate::picking::pick_vertex;

impl ViewerApp {
    pub(super) fn shortcuts(&mut self, ctx: &egui::Context) {
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        let pressed = |k: Key| ctx.input(|i| i.key_pressed(k));
        let cmd = ctx.input(|i| i.modifiers.command);
        self.transport_keys(&pressed);
        if cmd && pressed(Key::O) {
            self.open_dialog_for(None);
        } else if cmd && pressed(Key::Z) {
            self.undo_landmark();
        } else if !cmd {
            self.toggle_keys(&pressed);
        }
    }

    /// Space plays or pauses, the arrows step, Home and End jump to the ends.
    fn transport_keys(&mut self, pressed: &dyn Fn(Key) -> bool) {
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
    }

    /// R resets the view; W, L, G, H toggle wireframe, landmarks, regions, heatmap.
    fn toggle_keys(&mut self, pressed: &dyn Fn(Key) -> bool) {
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

    /// The mouse in view `side`: the editor's clicks and drags first, else the camera.
    pub(super) fn view_input(
        &mut self,
        ui: &egui::Ui,
        rect: Rect,
        side: usize,
        vp: &ViewProjection,
        response: &egui::Response,
    ) {
        let view = InView {
            ui,
            rect,
            side,
            vp,
            response,
        };
        if self.editor_on(side).is_some() && self.editor_input(&view) {
            return;
        }
        self.camera_input(&view);
    }

    /// The landmark editor's mouse: true when it took the input (a drag or a click).
    fn editor_input(&mut self, view: &InView) -> bool {
        if view.response.drag_started_by(PointerButton::Primary) {
            self.start_landmark_drag(view);
        }
        if self.editor.as_ref().and_then(|e| e.dragging).is_some() {
            self.drag_landmark(view);
            return true;
        }
        if view.response.clicked_by(PointerButton::Primary) {
            self.click_in_editor(view);
            return true;
        }
        false
    }

    /// Starts dragging a landmark that was under the cursor when the button went down.
    fn start_landmark_drag(&mut self, view: &InView) {
        let origin = view.ui.input(|i| i.pointer.press_origin());
        if let Some(p) = origin.or(view.response.interact_pointer_pos()) {
            if let Some(n) = self.landmark_at(view, p) {
                if let Some(ed) = &mut self.editor {
                    ed.dragging = Some((n, None));
                }
            }
        }
    }

    /// A landmark being dragged: follows the vertex under the cursor (ringed), and moves there
    /// when the button is released.
    fn drag_landmark(&mut self, view: &InView) {
        let target = view
            .response
            .interact_pointer_pos()
            .and_then(|p| self.vertex_at(view, p));
        if let (Some(ed), Some(v)) = (&mut self.editor, target) {
            if let Some((landmark, _)) = ed.dragging {
                ed.dragging = Some((landmark, Some(v)));
            }
        }
        if let Some(v) = self
            .editor
            .as_ref()
            .and_then(|e| e.dragging)
            .and_then(|d| d.1)
        {
            let buf = self.views[view.side].buffers.lock().expect("view buffers");
            if let Some(s) = buf
                .positions
                .get(v as usize)
                .and_then(|&q| view.vp.project(q))
            {
                let rect = view.rect;
                view.ui.painter_at(rect).circle_stroke(
                    Pos2::new(rect.left() + s.x, rect.top() + s.y),
                    7.0,
                    Stroke::new(2.0, Color32::from_rgb(255, 214, 90)),
                );
            }
        }
        if view.response.drag_stopped() {
            self.drop_landmark();
        }
    }

    /// A click on a landmark selects it; anywhere else on the mesh places the current one.
    fn click_in_editor(&mut self, view: &InView) {
        let at = view.response.interact_pointer_pos();
        if let Some(n) = at.and_then(|p| self.landmark_at(view, p)) {
            if let Some(ed) = &mut self.editor {
                let _ = ed.editor.select(n);
            }
            return;
        }
        if let Some(v) = at.and_then(|p| self.vertex_at(view, p)) {
            self.place_landmark(v);
        }
    }

    /// The editable landmark drawn at the screen point `p`.
    fn landmark_at(&self, view: &InView, p: Pos2) -> Option<usize> {
        let (x, y) = view.local(p);
        self.editable_landmark_at(view.side, view.vp, x, y)
    }

    /// The mesh vertex under the screen point `p`.
    fn vertex_at(&self, view: &InView, p: Pos2) -> Option<u32> {
        let buf = self.views[view.side].buffers.lock().ok()?;
        let topo = buf.topology.as_ref()?;
        let (x, y) = view.local(p);
        pick_vertex(&buf.positions, &topo.triangles, &view.vp.ray(x, y)).map(|h| h.vertex)
    }

    /// Orbit (left drag), pan (right or middle drag, shift+left drag), zoom (wheel, pinch),
    /// reset (double click).
    fn camera_input(&mut self, view: &InView) {
        let (ui, response) = (view.ui, view.response);
        let shift = ui.input(|i| i.modifiers.shift);
        let d = response.drag_delta();
        if response.dragged_by(PointerButton::Primary) && !shift {
            self.camera.orbit(d.x, d.y);
        } else if response.dragged_by(PointerButton::Secondary)
            || response.dragged_by(PointerButton::Middle)
            || (response.dragged_by(PointerButton::Primary) && shift)
        {
            self.camera.pan_by(d.x, d.y, view.rect.height());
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
}

/// One view's pointer this pass: where the view is, its projection, its response.
struct InView<'a> {
    ui: &'a egui::Ui,
    rect: Rect,
    side: usize,
    vp: &'a ViewProjection,
    response: &'a egui::Response,
}

impl InView<'_> {
    /// `p` in the view's own coordinates.
    fn local(&self, p: Pos2) -> (f32, f32) {
        (p.x - self.rect.left(), p.y - self.rect.top())
    }
}
