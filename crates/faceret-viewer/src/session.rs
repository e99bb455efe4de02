//! What is loaded and what each view shows: the source on the left; on the right a retargeted
//! output file, the engine running a bundle, the ground truth, or the bundle's target at rest.
//! Also the per-frame work of a view (positions, smooth normals, colours) — no UI here.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{anyhow, bail, Context as _};
use faceret::bundle::Bundle;
use faceret::Mesh;

use crate::engine::EngineTarget;
use crate::live::LiveFeed;
use crate::render::ViewBuffers;
use crate::scene::{sibling_landmarks, FileRole, Landmarks, LiveSide, Topology, Track};
use crate::shading::{
    heat_color, region_color, to_linear, vertex_errors, welded_normals, Rgb, SOURCE_COLOR,
    TARGET_COLOR,
};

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

/// How the views are coloured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coloring {
    pub regions: bool,
    pub heatmap: bool,
    /// Top of the heatmap's colour scale, mm.
    pub heat_max_mm: f32,
}

/// Error of the right view against the ground truth at one frame, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    pub mean: f32,
    pub max: f32,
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
                let track = Track::load(path)?;
                let summary = format!(
                    "source: {} ({} vertices, {} frames)",
                    track.label,
                    track.vertex_count(),
                    track.frame_count()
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
                let track = Track::load(path)?;
                let summary = format!(
                    "{}: {} ({} vertices, {} frames)",
                    role.label(),
                    track.label,
                    track.vertex_count(),
                    track.frame_count()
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
        self.source_landmarks = None;
        self.target_landmarks = None;
        self.refresh_landmarks();
        self.check_engine_source();
        Ok(match (&self.engine, &self.engine_error) {
            (Some(e), None) => format!("bundle {}: engine {}", dir.display(), e.describe()),
            (_, problem) => format!(
                "bundle {} (engine not running: {})",
                dir.display(),
                problem
                    .as_ref()
                    .map_or_else(|| "?".to_string(), ToString::to_string)
            ),
        })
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

    fn engine_usable(&self) -> bool {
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

    /// Fills the left view's buffers for `frame` (the rest pose when `rest`).
    pub fn compute_left(
        &mut self,
        frame: usize,
        rest: bool,
        coloring: &Coloring,
        out: &mut ViewBuffers,
    ) {
        let Some(source) = &mut self.source else {
            out.topology = None;
            return;
        };
        if rest {
            out.positions.clear();
            out.positions.extend_from_slice(&source.rig().positions);
        } else {
            source.fill(frame, &mut out.positions);
        }
        out.topology = Some(source.topology.clone());
        let regions = if coloring.regions {
            self.landmarks_for(false)
                .and_then(|l| l.regions.as_ref().ok())
        } else {
            None
        };
        finish(out, SOURCE_COLOR, regions, None, 0.0);
    }

    /// Fills the right view's buffers for `frame`; `source_positions` are the left view's
    /// (the engine's input). Returns the error against the ground truth when the heatmap is on.
    pub fn compute_right(
        &mut self,
        frame: usize,
        rest: bool,
        source_positions: &[[f32; 3]],
        coloring: &Coloring,
        out: &mut ViewBuffers,
    ) -> anyhow::Result<Option<ErrorStats>> {
        let Some(kind) = self.right() else {
            out.topology = None;
            return Ok(None);
        };
        let topology: Arc<Topology>;
        if rest {
            let t = self
                .right_track()
                .ok_or_else(|| anyhow!("no target mesh"))?;
            out.positions.clear();
            out.positions.extend_from_slice(&t.rig().positions);
            topology = t.topology.clone();
        } else {
            match kind {
                RightKind::Retargeted => {
                    let t = self.target_file.as_mut().expect("option listed");
                    t.fill(frame, &mut out.positions);
                    topology = t.topology.clone();
                }
                RightKind::GroundTruth => {
                    let t = self.gt.as_mut().expect("option listed");
                    t.fill(frame, &mut out.positions);
                    topology = t.topology.clone();
                }
                RightKind::BundleTarget => {
                    let t = self.bundle_target.as_mut().expect("option listed");
                    t.fill(frame, &mut out.positions);
                    topology = t.topology.clone();
                }
                RightKind::Engine => {
                    let engine = self.engine.as_mut().expect("option listed");
                    topology = engine.topology.clone();
                    if let Err(e) = engine.frame(frame, source_positions, &mut out.positions) {
                        out.topology = None;
                        return Err(e);
                    }
                }
            }
        }
        out.topology = Some(topology);
        let mut stats = None;
        let mut heat = None;
        if coloring.heatmap && !rest && self.heatmap_status().is_ok() {
            let gt = self.gt.as_mut().expect("checked");
            gt.fill(frame, &mut self.scratch);
            if vertex_errors(
                &out.positions,
                &self.scratch,
                self.mm_per_unit,
                &mut self.errors,
            )
            .is_some()
            {
                let n = self.errors.len().max(1) as f32;
                stats = Some(ErrorStats {
                    mean: self.errors.iter().sum::<f32>() / n,
                    max: self.errors.iter().copied().fold(0.0, f32::max),
                });
                heat = Some(&self.errors[..]);
            }
        }
        let regions = if coloring.regions && heat.is_none() {
            self.landmarks_for(true)
                .and_then(|l| l.regions.as_ref().ok())
        } else {
            None
        };
        finish(out, TARGET_COLOR, regions, heat, coloring.heat_max_mm);
        Ok(stats)
    }

    /// The largest per-vertex error (mm) of the right view against the ground truth over up
    /// to `samples` evenly spread frames: the heatmap's default scale.
    pub fn error_scale(&mut self, samples: usize) -> Option<f32> {
        self.heatmap_status().ok()?;
        let (frames, _) = self.timing();
        let samples = samples.clamp(1, frames.max(1));
        let mut src = Vec::new();
        let mut buffers = ViewBuffers::default();
        let coloring = Coloring {
            regions: false,
            heatmap: true,
            heat_max_mm: 1.0,
        };
        let mut worst = 0.0f32;
        for s in 0..samples {
            let frame = s * frames / samples;
            if let Some(source) = &mut self.source {
                source.fill(frame, &mut src);
            }
            if let Ok(Some(stats)) = self.compute_right(frame, false, &src, &coloring, &mut buffers)
            {
                worst = worst.max(stats.max);
            }
        }
        Some(worst)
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

impl Landmarks {
    /// The vertex count of the mesh these landmarks were checked against.
    pub fn regions_len(&self) -> usize {
        match &self.regions {
            Ok(r) => r.len(),
            Err(_) => usize::MAX,
        }
    }
}

fn file_label(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

fn find_landmarks(track: &Track) -> Option<Landmarks> {
    let path = sibling_landmarks(track.path.as_deref()?)?;
    Landmarks::load(&path, track.rig()).ok()
}

/// Normals and colours for the positions in `out`; bumps its version.
fn finish(
    out: &mut ViewBuffers,
    base: Rgb,
    regions: Option<&Vec<u32>>,
    heat: Option<&[f32]>,
    heat_max: f32,
) {
    let Some(topology) = &out.topology else {
        return;
    };
    welded_normals(
        &out.positions,
        &topology.triangles,
        &topology.welds,
        &mut out.normals,
    );
    let n = out.positions.len();
    out.colors.clear();
    match (heat, regions) {
        (Some(errors), _) if errors.len() == n => {
            let scale = if heat_max > 0.0 { 1.0 / heat_max } else { 0.0 };
            out.colors
                .extend(errors.iter().map(|&e| heat_color(e * scale)));
        }
        (_, Some(regions)) if regions.len() == n => {
            out.colors
                .extend(regions.iter().map(|&k| region_color(k as usize)));
        }
        _ => out.colors.resize(n, base),
    }
    for c in &mut out.colors {
        *c = to_linear(*c);
    }
    out.version = out.version.wrapping_add(1);
}

#[cfg(test)]
mod tests {
    use super::*;
    use faceret::{Animation, AnimationData};

    fn demo(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../models/demo")
            .join(name)
    }

    fn coloring(regions: bool, heatmap: bool) -> Coloring {
        Coloring {
            regions,
            heatmap,
            heat_max_mm: 5.0,
        }
    }

    #[test]
    fn demo_source_and_ground_truth_fill_both_views() {
        let mut s = Session::new(10.0, true);
        s.open(&demo("source_test_anim.glb"), FileRole::Source)
            .unwrap();
        s.open(&demo("target_test_gt.glb"), FileRole::GroundTruth)
            .unwrap();
        assert_eq!(s.right(), Some(RightKind::GroundTruth));
        assert_eq!(s.timing(), (90, 30.0));
        assert!(s.landmarks_for(false).is_some() && s.landmarks_for(true).is_some());
        assert!(
            s.heatmap_status().is_err(),
            "the ground truth against itself is no heatmap"
        );
        let (mut left, mut right) = (ViewBuffers::default(), ViewBuffers::default());
        s.compute_left(10, false, &coloring(true, false), &mut left);
        let stats = s
            .compute_right(
                10,
                false,
                &left.positions,
                &coloring(true, true),
                &mut right,
            )
            .unwrap();
        assert_eq!(stats, None);
        assert_eq!(left.positions.len(), 3311);
        assert_eq!(right.positions.len(), 3207);
        assert_eq!(right.normals.len(), 3207);
        // Regions colour the vertices in many colours.
        let mut distinct: Vec<[u32; 3]> = left.colors.iter().map(|c| c.map(f32::to_bits)).collect();
        distinct.sort_unstable();
        distinct.dedup();
        assert!(distinct.len() > 40, "{} colours", distinct.len());
        let v0 = right.version;
        let before = right.positions.clone();
        s.compute_right(
            60,
            false,
            &left.positions,
            &coloring(false, false),
            &mut right,
        )
        .unwrap();
        assert_ne!(right.version, v0);
        assert_ne!(right.positions, before, "the ground truth moves");
        assert!(right.colors.iter().all(|&c| c == to_linear(TARGET_COLOR)));
        // The inputs are remembered (never written over).
        assert!(s
            .inputs
            .iter()
            .any(|p| p.ends_with("target_landmarks.json")));
    }

    #[test]
    fn heatmap_of_a_retargeted_output_against_the_ground_truth() {
        // A stand-in "retargeted output": the ground truth's frames, shifted by 0.1 cm in x
        // on frame 20 only, written in the exact form (one morph target per frame).
        let gt_path = demo("target_test_gt.glb");
        let mut gt = Track::load(&gt_path).unwrap();
        let n = gt.vertex_count();
        let mut frames = Vec::new();
        let mut f = Vec::new();
        for i in 0..gt.frame_count() {
            gt.fill(i, &mut f);
            if i == 20 {
                for p in &mut f {
                    p[0] += 0.1;
                }
            }
            frames.extend_from_slice(&f);
        }
        let anim = Animation {
            name: "out".into(),
            fps: 30.0,
            data: AnimationData::Shapes {
                vertex_count: n,
                positions: frames,
            },
        };
        let dir = tempfile::tempdir().unwrap();
        let out_path = dir.path().join("anim_retargeted.glb");
        let mut rest = gt.rig().clone();
        rest.morph_targets.clear();
        faceret::io::gltf_write::write_glb(&out_path, &rest, &[anim]).unwrap();

        let mut s = Session::new(10.0, true);
        s.open(&demo("source_test_anim.glb"), FileRole::Source)
            .unwrap();
        s.open(&gt_path, FileRole::GroundTruth).unwrap();
        s.open(&out_path, FileRole::Retargeted).unwrap();
        assert_eq!(s.right(), Some(RightKind::Retargeted));
        assert_eq!(
            s.right_options(),
            vec![RightKind::Retargeted, RightKind::GroundTruth]
        );
        s.heatmap_status().unwrap();
        // Landmarks of the target come from the ground truth's folder.
        assert!(s.landmarks_for(true).is_some());
        let mut buf = ViewBuffers::default();
        let c = coloring(false, true);
        let stats = s
            .compute_right(20, false, &[], &c, &mut buf)
            .unwrap()
            .unwrap();
        assert!(
            (stats.mean - 1.0).abs() < 1e-3 && (stats.max - 1.0).abs() < 1e-3,
            "{stats:?}"
        );
        let want = to_linear(heat_color(1.0 / 5.0));
        assert!(buf
            .colors
            .iter()
            .all(|col| (0..3).all(|c| (col[c] - want[c]).abs() < 1e-3)));
        let stats = s
            .compute_right(21, false, &[], &c, &mut buf)
            .unwrap()
            .unwrap();
        assert!(stats.max < 1e-3, "{stats:?}");
        let scale = s.error_scale(90).unwrap();
        assert!((scale - 1.0).abs() < 1e-3, "{scale}");
        // The user may still pick the ground truth.
        s.right_choice = Some(RightKind::GroundTruth);
        assert_eq!(s.right(), Some(RightKind::GroundTruth));
        assert!(s.heatmap_status().is_err());
    }

    /// The engine path end to end on the engine's test fixture (a tiny untrained bundle: the
    /// plumbing, not the quality): a moving source on A, the right view from the engine.
    #[test]
    fn the_engine_drives_the_right_view_with_the_fixture_bundle() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/engine_tiny");
        if !dir.join(faceret::bundle::MANIFEST).is_file() {
            eprintln!("SKIPPED: no engine fixture bundle at {}", dir.display());
            return;
        }
        let bundle = Bundle::load(&dir).unwrap();
        let a = bundle.a.rest.clone();
        let nb = bundle.b.vertex_count();
        // The source: A's rest shape, its lower half pushed forward more in each frame.
        let mut frames = Vec::new();
        for f in 0..4 {
            frames.extend(a.positions.iter().map(|p| {
                let push = if p[1] < 0.0 { 0.3 * f as f32 } else { 0.0 };
                [p[0], p[1], p[2] + push]
            }));
        }
        let anim = Animation {
            name: "push".into(),
            fps: 30.0,
            data: AnimationData::Shapes {
                vertex_count: a.vertex_count(),
                positions: frames,
            },
        };
        let mut s = Session::new(10.0, false);
        s.source = Some(Track::new(None, "pushed A".into(), a, Some(anim)).unwrap());
        s.open_bundle(&dir).unwrap();
        if s.engine.is_none() {
            eprintln!("SKIPPED: the engine did not start: {:?}", s.engine_error);
            return;
        }
        assert!(s.engine_error.is_none(), "{:?}", s.engine_error);
        assert_eq!(s.right(), Some(RightKind::Engine));
        assert!(s.right_label().contains("engine"), "{}", s.right_label());
        assert!(s.landmarks_for(false).is_some() && s.landmarks_for(true).is_some());
        let (mut left, mut right) = (ViewBuffers::default(), ViewBuffers::default());
        let mut outs = Vec::new();
        for f in [0, 3] {
            s.compute_left(f, false, &coloring(true, false), &mut left);
            s.compute_right(
                f,
                false,
                &left.positions,
                &coloring(true, false),
                &mut right,
            )
            .unwrap();
            assert_eq!(right.positions.len(), nb);
            assert_eq!(right.normals.len(), nb);
            assert!(right.positions.iter().flatten().all(|c| c.is_finite()));
            outs.push(right.positions.clone());
        }
        assert_ne!(outs[0], outs[1], "another source frame, another output");
        // A cached frame comes back the same.
        s.compute_left(0, false, &coloring(false, false), &mut left);
        s.compute_right(
            0,
            false,
            &left.positions,
            &coloring(false, false),
            &mut right,
        )
        .unwrap();
        assert_eq!(right.positions, outs[0]);
        // A source of another size: the engine says so instead of running.
        let mut other = Session::new(10.0, false);
        other
            .open(&demo("source_test_anim.glb"), FileRole::Source)
            .unwrap();
        other.open_bundle(&dir).unwrap();
        match &other.engine_error {
            Some(EngineProblem::Source(faceret::Error::VertexCount { got, expected, .. })) => {
                assert_eq!((*got, *expected), (3311, 324));
            }
            e => panic!("not a vertex count problem: {e:?}"),
        }
        let err = other.engine_error.as_ref().unwrap().to_string();
        assert!(err.contains("3311") && err.contains("324"), "{err}");
        assert_ne!(other.right(), Some(RightKind::Engine));
    }

    #[test]
    fn the_engine_drives_the_right_view_with_the_demo_bundle() {
        let dir = demo("");
        if !dir.join(faceret::bundle::MANIFEST).is_file() {
            eprintln!("SKIPPED: no demo bundle yet (models/demo/faceret.json)");
            return;
        }
        let mut s = Session::new(10.0, false);
        s.open(&demo("source_test_anim.glb"), FileRole::Source)
            .unwrap();
        s.open(&demo("target_test_gt.glb"), FileRole::GroundTruth)
            .unwrap();
        s.open_bundle(&dir).unwrap();
        if s.engine.is_none() {
            eprintln!("SKIPPED: the engine did not start: {:?}", s.engine_error);
            return;
        }
        assert!(s.engine_error.is_none(), "{:?}", s.engine_error);
        assert_eq!(s.right(), Some(RightKind::Engine));
        let n = s.bundle.as_ref().unwrap().b.vertex_count();
        assert!(
            s.landmarks_for(true).is_some(),
            "the bundle's target landmarks"
        );
        let (mut left, mut right) = (ViewBuffers::default(), ViewBuffers::default());
        let mut frames = Vec::new();
        for f in [10, 50] {
            s.compute_left(f, false, &coloring(false, false), &mut left);
            s.compute_right(
                f,
                false,
                &left.positions,
                &coloring(false, false),
                &mut right,
            )
            .unwrap();
            assert_eq!(right.positions.len(), n);
            assert!(right.positions.iter().flatten().all(|c| c.is_finite()));
            frames.push(right.positions.clone());
        }
        assert_ne!(
            frames[0], frames[1],
            "the retargeted target moves with the source"
        );
        if s.heatmap_status().is_ok() {
            let stats = s
                .compute_right(
                    50,
                    false,
                    &left.positions,
                    &coloring(false, true),
                    &mut right,
                )
                .unwrap()
                .unwrap();
            assert!(stats.mean.is_finite() && stats.max >= stats.mean);
            eprintln!(
                "demo bundle, frame 50: mean {:.3} mm, max {:.3} mm",
                stats.mean, stats.max
            );
        }
    }

    #[test]
    fn opening_bad_files_fails_with_their_names_and_keeps_the_session() {
        let mut s = Session::new(10.0, true);
        s.open(&demo("source_test_anim.glb"), FileRole::Source)
            .unwrap();
        let err = format!(
            "{:#}",
            s.open(Path::new("/nonexistent/x.glb"), FileRole::GroundTruth)
                .unwrap_err()
        );
        assert!(err.contains("/nonexistent/x.glb"), "{err}");
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad_landmarks.json");
        std::fs::write(&bad, br#"{"scheme":"ibug68","indices":[1,2,3]}"#).unwrap();
        let err = format!("{:#}", s.open(&bad, FileRole::SourceLandmarks).unwrap_err());
        assert!(
            err.contains("bad_landmarks.json") && err.contains("68"),
            "{err}"
        );
        let err = format!("{:#}", s.open(dir.path(), FileRole::Bundle).unwrap_err());
        assert!(err.contains("faceret.json"), "{err}");
        let mut empty = Session::new(10.0, true);
        let err = empty.open(&demo("source_landmarks.json"), FileRole::SourceLandmarks);
        assert!(err.unwrap_err().to_string().contains("source mesh"));
        assert!(s.source.is_some());
        assert_eq!(s.right(), None);
    }

    #[test]
    fn a_live_session_plays_the_feed_as_it_grows() {
        let bundle = Bundle::load(&demo("")).unwrap();
        let (a, b) = (bundle.a.rest.clone(), bundle.b.rest.clone());
        let feed = crate::live::LiveFeed::new(a.vertex_count(), b.vertex_count(), 1 << 24);
        let mut s = Session::live(
            feed.clone(),
            ("a (live)".into(), a.clone()),
            ("b (live)".into(), b.clone()),
        )
        .unwrap();
        assert_eq!(s.right(), Some(RightKind::Retargeted));
        // No frame yet: both at rest.
        let (mut left, mut right) = (ViewBuffers::default(), ViewBuffers::default());
        let plain = coloring(false, false);
        s.compute_left(0, false, &plain, &mut left);
        assert_eq!(left.positions, a.positions);
        for k in 0..3 {
            let moved = |m: &Mesh| -> Vec<[f32; 3]> {
                m.positions
                    .iter()
                    .map(|p| [p[0], p[1] + k as f32, p[2]])
                    .collect()
            };
            feed.push(&moved(&a), &moved(&b));
        }
        feed.set_fps(30.0);
        assert_eq!(s.timing(), (3, 30.0));
        s.compute_left(2, false, &plain, &mut left);
        s.compute_right(2, false, &left.positions, &plain, &mut right)
            .unwrap();
        assert_eq!(left.positions[0][1], a.positions[0][1] + 2.0);
        assert_eq!(right.positions[5][1], b.positions[5][1] + 2.0);
        assert_eq!(right.normals.len(), b.vertex_count());
        // Past the newest frame: the newest.
        s.compute_left(99, false, &plain, &mut left);
        assert_eq!(left.positions[0][1], a.positions[0][1] + 2.0);
    }
}
