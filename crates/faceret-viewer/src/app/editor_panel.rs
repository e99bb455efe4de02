//! The landmark editor's side of the app: starting it on a side, the panel (the reference
//! picture, which landmark comes next, prev / next / undo / clear, where to save), the edits
//! the views' clicks and drags make, and saving the file (all 88 landmarks, never over an
//! input). The editing itself is [`crate::editor::LandmarkEditor`].

use std::path::{Path, PathBuf};

use eframe::egui::{self, Color32, RichText};

use super::picture::reference_picture;
use super::{ViewerApp, RIGHT};
use crate::editor::{EditError, LandmarkEditor};
use crate::reference;

/// The editor and what the panel shows of it.
pub(super) struct EditorUi {
    /// Editing the right (target) view's mesh, else the source's.
    pub(super) right: bool,
    pub(super) editor: LandmarkEditor,
    /// The 20 extra landmarks, once all 68 are placed.
    pub(super) derived: Option<Vec<u32>>,
    save_path: String,
    /// The landmark being dragged and the vertex it would move to.
    pub(super) dragging: Option<(usize, Option<u32>)>,
}

impl ViewerApp {
    /// The editor when it edits view `side`'s mesh.
    pub(super) fn editor_on(&self, side: usize) -> Option<&EditorUi> {
        self.editor.as_ref().filter(|e| e.right == (side == RIGHT))
    }

    /// Opens the editor on the source (`right` false) or the right view's mesh, starting from
    /// its landmarks when it has some; playback stops (the editor shows the rest pose).
    pub(super) fn start_editor(&mut self, right: bool) {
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
        self.invalidate_views();
    }

    /// Closes the editor when its side's mesh changed size (a new file was opened).
    pub(super) fn drop_stale_editor(&mut self) {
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

    /// One edit of the landmarks: a refused one is said in the status line; the derived
    /// landmarks follow.
    fn edit_landmarks(&mut self, edit: impl FnOnce(&mut EditorUi) -> Result<(), EditError>) {
        let Some(mut ed) = self.editor.take() else {
            return;
        };
        if let Err(e) = edit(&mut ed) {
            self.say(e.to_string(), true);
        }
        self.refresh_derived(&mut ed);
        self.editor = Some(ed);
    }

    /// Ctrl+Z.
    pub(super) fn undo_landmark(&mut self) {
        self.edit_landmarks(|ed| {
            ed.editor.undo();
            Ok(())
        });
    }

    /// Places the current landmark on vertex `v`.
    pub(super) fn place_landmark(&mut self, v: u32) {
        self.edit_landmarks(|ed| ed.editor.place(v));
    }

    /// Ends a drag: the landmark moves to the vertex it was dragged to, if any.
    pub(super) fn drop_landmark(&mut self) {
        self.edit_landmarks(|ed| match ed.dragging.take() {
            Some((landmark, Some(v))) => ed.editor.move_to(landmark, v),
            _ => Ok(()),
        });
    }

    pub(super) fn editor_panel(&mut self, ui: &mut egui::Ui) {
        let Some(mut ed) = self.editor.take() else {
            return;
        };
        let mut close = false;
        egui::Panel::right("editor")
            .resizable(false)
            .exact_size(300.0)
            .show(ui, |ui| {
                ui.add_space(6.0);
                heading(ui, &ed);
                if let Some(i) = reference_picture(ui, &ed.editor, ed.derived.is_some()) {
                    let _ = ed.editor.select(i);
                }
                progress(ui, &ed);
                if edit_buttons(ui, &mut ed) {
                    self.refresh_derived(&mut ed);
                }
                close = self.save_controls(ui, &mut ed);
            });
        if close {
            self.invalidate_views();
        } else {
            self.editor = Some(ed);
        }
    }

    /// Where to save, Save (once all 68 are placed) and Close; true when closed.
    fn save_controls(&mut self, ui: &mut egui::Ui, ed: &mut EditorUi) -> bool {
        let mut close = false;
        ui.add_space(8.0);
        ui.label("save as");
        ui.add(egui::TextEdit::singleline(&mut ed.save_path).desired_width(f32::INFINITY));
        ui.horizontal(|ui| {
            if ui
                .add_enabled(ed.editor.is_complete(), egui::Button::new("Save"))
                .clicked()
            {
                self.save_landmarks(ed);
            }
            if ui.button("Close editor").clicked() {
                close = true;
            }
        });
        close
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
}

/// Which side is edited, and how.
fn heading(ui: &mut egui::Ui, ed: &EditorUi) {
    ui.heading(format!(
        "Landmarks: {}",
        if ed.right { "target" } else { "source" }
    ));
    ui.label(
        RichText::new(
            "Click a vertex to place the highlighted landmark; click a placed one (or a dot in \
             the picture) to choose it, drag one to move it.",
        )
        .size(12.0)
        .color(Color32::from_gray(175)),
    );
    ui.add_space(4.0);
}

/// The next landmark's number and name, and how many are placed.
fn progress(ui: &mut egui::Ui, ed: &EditorUi) {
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
}

/// prev / next / undo, clear this / clear all; true when the landmarks changed.
fn edit_buttons(ui: &mut egui::Ui, ed: &mut EditorUi) -> bool {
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
    changed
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
}
