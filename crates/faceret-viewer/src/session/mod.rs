//! What is loaded and what each view shows: the source on the left; on the right a retargeted
//! output file, the engine running a bundle, the ground truth, or the bundle's target at rest.
//! Also the per-frame work of a view (positions, smooth normals, colours) — no UI here.
//!
//! `load` opens what the views show, `frame` computes a view's frame; this module says which
//! view shows what.

mod frame;
mod load;
#[cfg(test)]
mod tests;

use std::path::PathBuf;
use std::sync::Arc;

use faceret::bundle::Bundle;

use crate::engine::EngineTarget;
use crate::live::LiveFeed;
use crate::scene::{Landmarks, Track};
pub use frame::{Coloring, ErrorStats};

/// What the right view shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RightKind {
    /// A retargeted output file (`--target`).
    Retargeted,
    /// The engine, running the bundle on the source frames.
    Engine,
    /// The ground-truth animation (`--gt`).
    GroundTruth,
    /// The bundle's target character at rest.
    BundleTarget,
}

impl RightKind {
    pub fn label(self) -> &'static str {
        match self {
            RightKind::Retargeted => "retargeted output",
            RightKind::Engine => "engine (live)",
            RightKind::GroundTruth => "ground truth",
            RightKind::BundleTarget => "bundle target (rest)",
        }
    }
}

/// Why the engine is not running while a bundle is loaded: a kind the session acts on (a
/// source that fits again clears [`EngineProblem::Source`]), shown as one line.
#[derive(Debug, Clone)]
pub enum EngineProblem {
    /// `--no-engine`.
    Off,
    /// The bundle's model did not open: the library's error, by kind (an operator the
    /// backend does not run, a broken model, ...).
    Open {
        bundle: PathBuf,
        error: faceret::Error,
    },
    /// The source loaded is not the bundle's source character
    /// ([`faceret::Error::VertexCount`]).
    Source(faceret::Error),
}

impl std::fmt::Display for EngineProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EngineProblem::Off => f.write_str("the engine is off (--no-engine)"),
            EngineProblem::Open { bundle, error } => {
                write!(f, "cannot run the model of {}: {error}", bundle.display())
            }
            EngineProblem::Source(error) => write!(f, "{error}"),
        }
    }
}

/// Everything loaded.
pub struct Session {
    pub source: Option<Track>,
    pub source_landmarks: Option<Landmarks>,
    pub target_file: Option<Track>,
    pub gt: Option<Track>,
    pub bundle: Option<Bundle>,
    bundle_target: Option<Track>,
    pub engine: Option<EngineTarget>,
    /// Why the engine is not running, when a bundle is loaded but the engine is not.
    pub engine_error: Option<EngineProblem>,
    pub no_engine: bool,
    pub target_landmarks: Option<Landmarks>,
    /// The user's choice for the right view (falls back when unavailable).
    pub right_choice: Option<RightKind>,
    /// Files read in this session (never written over).
    pub inputs: Vec<PathBuf>,
    pub mm_per_unit: f32,
    /// The live stream both views play (`faceret live --view`).
    pub live: Option<Arc<LiveFeed>>,
    /// Bumped on every change of what is loaded (and every live frame).
    pub version: u64,
    scratch: Vec<[f32; 3]>,
    errors: Vec<f32>,
}

impl Session {
    /// The right-view choices there are, best first.
    pub fn right_options(&self) -> Vec<RightKind> {
        let mut v = Vec::new();
        if self.target_file.is_some() {
            v.push(RightKind::Retargeted);
        }
        if self.engine_usable() {
            v.push(RightKind::Engine);
        }
        if self.gt.is_some() {
            v.push(RightKind::GroundTruth);
        }
        if self.bundle_target.is_some() {
            v.push(RightKind::BundleTarget);
        }
        v
    }

    /// What the right view shows now.
    pub fn right(&self) -> Option<RightKind> {
        let options = self.right_options();
        match self.right_choice {
            Some(c) if options.contains(&c) => Some(c),
            _ => options.first().copied(),
        }
    }

    /// The track behind the right view (for the engine: the bundle's target at rest).
    pub fn right_track(&self) -> Option<&Track> {
        match self.right()? {
            RightKind::Retargeted => self.target_file.as_ref(),
            RightKind::GroundTruth => self.gt.as_ref(),
            RightKind::Engine | RightKind::BundleTarget => self.bundle_target.as_ref(),
        }
    }

    pub fn right_vertex_count(&self) -> Option<usize> {
        self.right_track().map(Track::vertex_count)
    }

    pub fn right_label(&self) -> String {
        match (self.right(), self.right_track()) {
            (Some(RightKind::Engine), Some(t)) => format!(
                "{} driven by the engine ({})",
                t.label.replace(" (bundle target, rest)", ""),
                self.engine
                    .as_ref()
                    .map(|e| e.describe())
                    .unwrap_or_default()
                    .split(',')
                    .next()
                    .unwrap_or_default()
            ),
            (Some(kind), Some(t)) => format!("{}: {}", kind.label(), t.label),
            _ => "no target: open a retargeted output, a bundle or a ground truth".into(),
        }
    }

    /// Frames and rate of the timeline: the source's, else the right view's.
    pub fn timing(&self) -> (usize, f32) {
        self.source
            .as_ref()
            .or(self.right_track())
            .map_or((1, faceret::io::DEFAULT_FPS), |t| {
                (t.frame_count(), t.fps())
            })
    }

    /// Whether the heatmap can be shown, or why not.
    pub fn heatmap_status(&self) -> Result<(), String> {
        let Some(gt) = &self.gt else {
            return Err("needs a ground truth (--gt)".into());
        };
        match self.right() {
            Some(RightKind::Retargeted | RightKind::Engine) => {}
            Some(RightKind::GroundTruth) => {
                return Err("the right view shows the ground truth itself".into())
            }
            _ => return Err("needs a retargeted output or the engine on the right".into()),
        }
        let n = self.right_vertex_count().unwrap_or(0);
        if n != gt.vertex_count() {
            return Err(format!(
                "the ground truth has {} vertices, the right view {n}",
                gt.vertex_count()
            ));
        }
        Ok(())
    }

    /// Landmarks to draw on a view: the side's, if they fit its mesh.
    pub fn landmarks_for(&self, right: bool) -> Option<&Landmarks> {
        let (lm, n) = if right {
            (self.target_landmarks.as_ref(), self.right_vertex_count())
        } else {
            (
                self.source_landmarks.as_ref(),
                self.source.as_ref().map(Track::vertex_count),
            )
        };
        lm.filter(|lm| Some(lm.regions_len()) == n)
    }
}
