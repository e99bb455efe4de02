//! Loading: files opened by role (a source, a retargeted output, the ground truth, a bundle
//! with its engine), landmarks found beside them or set, and the live stream.
//!
//! With a bundle loaded, a file is opened as `faceret run` opens it: the bundle's character is
//! picked out of it by the library's run workflow ([`faceret::workflow::source`]), so a whole
//! avatar shows as its face mesh, the one a run would retarget (or, on the right, the one
//! `--target-rig` would pick). A bundle opened after a file picks the character out of it then.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{anyhow, bail, Context as _};
use faceret::bundle::Bundle;
use faceret::workflow::source::BundleCharacter;
use faceret::Mesh;

use super::{EngineProblem, RightKind, Session};
use crate::engine::EngineTarget;
use crate::live::LiveFeed;
use crate::scene::{file_label, sibling_landmarks, FileRole, Landmarks, LiveSide, Track};

impl Session {
    pub fn new(mm_per_unit: f32, no_engine: bool) -> Session {
        Session {
            source: None,
            source_landmarks: None,
            target_file: None,
            gt: None,
            bundle: None,
            bundle_target: None,
            engine: None,
            engine_error: None,
            no_engine,
            target_landmarks: None,
            right_choice: None,
            inputs: Vec::new(),
            mm_per_unit: if mm_per_unit.is_finite() && mm_per_unit > 0.0 {
                mm_per_unit
            } else {
                10.0
            },
            live: None,
            version: 0,
            scratch: Vec::new(),
            errors: Vec::new(),
        }
    }

    /// A session playing a live feed: A's frames on `source` on the left, B's retargeted
    /// frames on `target` on the right.
    pub fn live(
        feed: Arc<LiveFeed>,
        source: (String, Mesh),
        target: (String, Mesh),
    ) -> anyhow::Result<Session> {
        let mut s = Session::new(10.0, true);
        let side = |target| LiveSide {
            feed: feed.clone(),
            target,
        };
        s.source = Some(Track::live(source.0, source.1, side(false))?);
        s.target_file = Some(Track::live(target.0, target.1, side(true))?);
        s.right_choice = Some(RightKind::Retargeted);
        s.live = Some(feed);
        s.version += 1;
        Ok(s)
    }

    fn touch(&mut self, path: &Path) {
        self.version += 1;
        if !self.inputs.iter().any(|p| p == path) {
            self.inputs.push(path.to_path_buf());
        }
    }

    /// Opens `path` as `role`; returns a one-line summary for the status bar.
    pub fn open(&mut self, path: &Path, role: FileRole) -> anyhow::Result<String> {
        match role {
            FileRole::Source => {
                let (track, notes) = self.load_track(path, false)?;
                let summary = format!(
                    "source: {} ({} vertices, {} frames){}",
                    track.label,
                    track.vertex_count(),
                    track.frame_count(),
                    said(&notes)
                );
                self.touch(path);
                self.source = Some(track);
                self.source_landmarks = None;
                if let Some(engine) = &mut self.engine {
                    engine.clear_cache();
                }
                self.refresh_landmarks();
                self.check_engine_source();
                Ok(summary)
            }
            FileRole::Retargeted | FileRole::GroundTruth => {
                let (track, notes) = self.load_track(path, true)?;
                let summary = format!(
                    "{}: {} ({} vertices, {} frames){}",
                    role.label(),
                    track.label,
                    track.vertex_count(),
                    track.frame_count(),
                    said(&notes)
                );
                self.touch(path);
                if role == FileRole::Retargeted {
                    self.target_file = Some(track);
                    self.right_choice = Some(RightKind::Retargeted);
                } else {
                    self.gt = Some(track);
                }
                self.refresh_landmarks();
                Ok(summary)
            }
            FileRole::Bundle => self.open_bundle(path),
            FileRole::SourceLandmarks | FileRole::TargetLandmarks => {
                let source = role == FileRole::SourceLandmarks;
                let rig = if source {
                    self.source.as_ref().map(|t| t.rig())
                } else {
                    self.right_track().map(|t| t.rig())
                }
                .ok_or_else(|| {
                    anyhow!(
                        "open the {} mesh before its landmarks",
                        if source { "source" } else { "target" }
                    )
                })?;
                let lm = Landmarks::load(path, rig)?;
                self.touch(path);
                let summary = format!("{}: {}", role.label(), path.display());
                if source {
                    self.source_landmarks = Some(lm);
                } else {
                    self.target_landmarks = Some(lm);
                }
                Ok(summary)
            }
        }
    }

    /// Loads a bundle: its landmarks for both sides, its target at rest, and (unless
    /// `no_engine`) the engine.
    pub fn open_bundle(&mut self, dir: &Path) -> anyhow::Result<String> {
        let bundle = Bundle::load(dir)
            .map_err(crate::scene::flat)
            .context("cannot open the model bundle")?;
        for p in [
            dir.join(faceret::bundle::MANIFEST),
            bundle.a.rest_path.clone(),
            bundle.b.rest_path.clone(),
            bundle.a.landmarks_path.clone(),
            bundle.b.landmarks_path.clone(),
            bundle.model_path.clone(),
        ] {
            self.touch(&p);
        }
        self.bundle_target = Some(Track::new(
            Some(bundle.b.rest_path.clone()),
            format!("{} (bundle target, rest)", file_label(&bundle.b.rest_path)),
            bundle.b.rest.clone(),
            None,
        )?);
        if self.source.is_none() {
            self.source = Some(Track::new(
                Some(bundle.a.rest_path.clone()),
                format!("{} (bundle source, rest)", file_label(&bundle.a.rest_path)),
                bundle.a.rest.clone(),
                None,
            )?);
        }
        self.engine = None;
        self.engine_error = None;
        if self.no_engine {
            self.engine_error = Some(EngineProblem::Off);
        } else {
            match EngineTarget::open(bundle.clone()) {
                Ok(engine) => self.engine = Some(engine),
                Err(error) => {
                    self.engine_error = Some(EngineProblem::Open {
                        bundle: dir.to_path_buf(),
                        error,
                    })
                }
            }
        }
        self.bundle = Some(bundle);
        let picked = self.pick_characters();
        self.source_landmarks = None;
        self.target_landmarks = None;
        self.refresh_landmarks();
        self.check_engine_source();
        let opened = match (&self.engine, &self.engine_error) {
            (Some(e), None) => format!("bundle {}: engine {}", dir.display(), e.describe()),
            (_, problem) => format!(
                "bundle {} (engine not running: {})",
                dir.display(),
                problem
                    .as_ref()
                    .map_or_else(|| "?".to_string(), ToString::to_string)
            ),
        };
        Ok(opened + &said(&picked))
    }

    /// The track of a file on one side (`right`: B's side). With a bundle, the bundle's
    /// character picked out of it as `faceret run` picks it; a file without the character
    /// (or without a bundle) opens whole, as it is — the viewer shows any mesh, and the
    /// engine says why it cannot run one that is not A.
    fn load_track(&self, path: &Path, right: bool) -> anyhow::Result<(Track, Vec<String>)> {
        let Some(bundle) = &self.bundle else {
            return Ok((Track::load(path)?, Vec::new()));
        };
        let sought = if right {
            BundleCharacter::target(&bundle.b)
        } else {
            BundleCharacter::source(&bundle.a, false)
        };
        match Track::load_character(path, &sought.wanted()) {
            Ok(found) => Ok(found),
            Err(_) => Ok((Track::load(path)?, Vec::new())),
        }
    }

    /// Files opened before the bundle that are not its characters whole (a whole avatar),
    /// opened again as the character in them; returns what was picked.
    fn pick_characters(&mut self) -> Vec<String> {
        let Some((a, b)) = self
            .bundle
            .as_ref()
            .map(|x| (x.a.vertex_count(), x.b.vertex_count()))
        else {
            return Vec::new();
        };
        let mut notes = Vec::new();
        let source = self.source.take();
        self.source = self.picked(source, a, false, &mut notes);
        let target = self.target_file.take();
        self.target_file = self.picked(target, b, true, &mut notes);
        let gt = self.gt.take();
        self.gt = self.picked(gt, b, true, &mut notes);
        notes
    }

    /// `track` again as the character of `count` vertices in its file, when it is not that
    /// already and the file holds it; else as it is.
    fn picked(
        &mut self,
        track: Option<Track>,
        count: usize,
        right: bool,
        notes: &mut Vec<String>,
    ) -> Option<Track> {
        let track = track?;
        let Some(path) = track.path.clone().filter(|_| track.vertex_count() != count) else {
            return Some(track);
        };
        match self.load_track(&path, right) {
            Ok((again, said)) if again.vertex_count() == count => {
                notes.extend(said);
                self.version += 1;
                Some(again)
            }
            _ => Some(track),
        }
    }

    /// The engine can only run a source with the bundle's source vertex count.
    fn check_engine_source(&mut self) {
        if let (Some(engine), Some(source)) = (&self.engine, &self.source) {
            if engine.source_vertex_count() != source.vertex_count() {
                self.engine_error = Some(EngineProblem::Source(
                    engine.source_mismatch(&source.label, source.vertex_count()),
                ));
            } else if matches!(self.engine_error, Some(EngineProblem::Source(_))) {
                self.engine_error = None;
            }
        }
    }

    pub(super) fn engine_usable(&self) -> bool {
        self.engine.is_some() && self.engine_error.is_none() && self.source.is_some()
    }

    /// Finds landmarks not given explicitly: the bundle's (when the vertex counts match),
    /// else a `NAME_landmarks.json` beside the mesh file. Failures leave them unset.
    fn refresh_landmarks(&mut self) {
        if self.source_landmarks.is_none() {
            if let Some(src) = &self.source {
                self.source_landmarks = self
                    .bundle
                    .as_ref()
                    .filter(|b| b.a.vertex_count() == src.vertex_count())
                    .map(|b| Landmarks::from_tables(Some(b.a.landmarks_path.clone()), &b.a.tables))
                    .or_else(|| find_landmarks(src));
            }
        }
        if self.target_landmarks.is_none() {
            let bundle_b = self
                .bundle
                .as_ref()
                .map(|b| Landmarks::from_tables(Some(b.b.landmarks_path.clone()), &b.b.tables));
            self.target_landmarks = bundle_b
                .filter(|lm| Some(lm.regions_len()) == self.right_vertex_count())
                .or_else(|| self.target_file.as_ref().and_then(find_landmarks))
                .or_else(|| self.gt.as_ref().and_then(find_landmarks));
        }
        if let Some(lm) = &self.source_landmarks {
            if let Some(p) = lm.path.clone() {
                self.touch(&p);
            }
        }
        if let Some(lm) = &self.target_landmarks {
            if let Some(p) = lm.path.clone() {
                self.touch(&p);
            }
        }
    }

    /// Puts landmarks edited and saved in the editor on a side.
    pub fn set_landmarks(
        &mut self,
        right: bool,
        path: PathBuf,
        indices: Vec<u32>,
    ) -> anyhow::Result<()> {
        let rig = if right {
            self.right_track().map(|t| t.rig())
        } else {
            self.source.as_ref().map(|t| t.rig())
        }
        .ok_or_else(|| anyhow!("no mesh on that side"))?;
        if indices.iter().any(|&i| i as usize >= rig.vertex_count()) {
            bail!("the landmarks do not fit the mesh");
        }
        let lm = Landmarks::from_indices(Some(path), indices, rig);
        if right {
            self.target_landmarks = Some(lm);
        } else {
            self.source_landmarks = Some(lm);
        }
        self.version += 1;
        Ok(())
    }
}

/// Notes after a summary: `; using 'Head' (...) of avatar.glb`.
fn said(notes: &[String]) -> String {
    notes.iter().map(|n| format!("; {n}")).collect()
}

fn find_landmarks(track: &Track) -> Option<Landmarks> {
    let path = sibling_landmarks(track.path.as_deref()?)?;
    Landmarks::load(&path, track.rig()).ok()
}
