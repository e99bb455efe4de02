//! Opening files: the File > Open... window (a path and the role to open it as, guessed from
//! the name), files dropped on the window (bundles and sources first) and the overlay while
//! they hover; and the Help > Controls window.

use std::path::{Path, PathBuf};

use eframe::egui::{self, Align2, Color32, FontId, Key, Rect, RichText};

use super::ViewerApp;
use crate::scene::FileRole;

/// The File > Open... window's state.
pub(super) struct OpenDialog {
    path: String,
    role: FileRole,
    /// Why the last try failed.
    error: Option<String>,
}

/// What the Controls window lists: keys or gestures, and what they do.
const CONTROLS: [(&str, &str); 8] = [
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
];

impl ViewerApp {
    /// Opens the File > Open... window, on `path` when given (its role guessed).
    pub(super) fn open_dialog_for(&mut self, path: Option<PathBuf>) {
        let role = path.as_deref().map_or(FileRole::Source, FileRole::guess);
        self.open_dialog = Some(OpenDialog {
            path: path.map(|p| p.display().to_string()).unwrap_or_default(),
            role,
            error: None,
        });
    }

    /// Opens the files dropped on the window, each in the role its name suggests.
    pub(super) fn handle_drops(&mut self, ctx: &egui::Context) {
        for p in dropped_files(ctx) {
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

    /// While files hover the window: what each would be opened as.
    pub(super) fn drop_overlay(&self, ui: &egui::Ui, rect: Rect) {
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

    pub(super) fn dialogs(&mut self, ctx: &egui::Context) {
        self.open_window(ctx);
        if self.show_help {
            self.controls_window(ctx);
        }
    }

    /// File > Open...: stays open with the error when the file does not open.
    fn open_window(&mut self, ctx: &egui::Context) {
        let Some(mut dlg) = self.open_dialog.take() else {
            return;
        };
        let mut keep = true;
        let mut submit = false;
        egui::Window::new("Open a file")
            .collapsible(false)
            .resizable(false)
            .anchor(Align2::CENTER_CENTER, [0.0, 0.0])
            .show(ctx, |ui| {
                submit = open_form(ui, &mut dlg);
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

    fn controls_window(&mut self, ctx: &egui::Context) {
        egui::Window::new("Controls")
            .open(&mut self.show_help)
            .collapsible(false)
            .show(ctx, |ui| {
                for (k, v) in CONTROLS {
                    ui.horizontal(|ui| {
                        ui.label(RichText::new(k).monospace().strong());
                        ui.label(v);
                    });
                }
            });
    }
}

/// The files dropped this pass, bundles and sources first so that landmarks and outputs find
/// their meshes.
fn dropped_files(ctx: &egui::Context) -> Vec<PathBuf> {
    let mut dropped: Vec<PathBuf> = ctx.input(|i| {
        i.raw
            .dropped_files
            .iter()
            .map(|f| f.path().to_path_buf())
            .collect()
    });
    dropped.sort_by_key(|p| match FileRole::guess(p) {
        FileRole::Bundle => 0,
        FileRole::Source => 1,
        FileRole::Retargeted | FileRole::GroundTruth => 2,
        _ => 3,
    });
    dropped
}

/// The path (Enter submits), the role and the last error; true when Enter was pressed.
fn open_form(ui: &mut egui::Ui, dlg: &mut OpenDialog) -> bool {
    ui.label("Path (a file, or a bundle folder):");
    let edit = ui.add(
        egui::TextEdit::singleline(&mut dlg.path)
            .desired_width(460.0)
            .hint_text("models/demo/source_test_anim.glb"),
    );
    if edit.changed() {
        dlg.role = FileRole::guess(Path::new(dlg.path.trim()));
    }
    let submit = edit.lost_focus() && ui.input(|i| i.key_pressed(Key::Enter));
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
    submit
}
