//! What the views show, loaded from files: animated meshes ([`Track`]), their landmarks and
//! landmark regions ([`Landmarks`]), and how files are recognised when opened or dropped.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context as _};
use faceret::landmarks::LandmarkFile;
use faceret::tables::PoolingTables;
use faceret::workflow::part::Wanted;
use faceret::workflow::source::{read_character, SourceSpec};
use faceret::{Animation, Mesh, RigSampler};

use crate::live::LiveFeed;

/// A unique id for a mesh topology (so the renderer knows when to re-upload indices).
pub fn next_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// The triangles and edges of a mesh, shared with the renderer.
#[derive(Debug)]
pub struct Topology {
    pub id: u64,
    pub triangles: Vec<[u32; 3]>,
    pub edges: Vec<[u32; 2]>,
    /// Vertices the indices need (largest index + 1).
    pub needs_vertices: usize,
    /// Which vertex each one shares its shading normal with (the copies a UV seam makes of a
    /// vertex: [`crate::shading::seam_welds`], found on the rest shape).
    pub welds: Vec<u32>,
}

impl Topology {
    pub fn of(mesh: &Mesh) -> Arc<Topology> {
        let needs_vertices = mesh
            .triangles
            .iter()
            .flatten()
            .max()
            .map_or(0, |&m| m as usize + 1);
        Arc::new(Topology {
            id: next_id(),
            triangles: mesh.triangles.clone(),
            edges: mesh.edges().into_iter().map(|(a, b)| [a, b]).collect(),
            needs_vertices,
            welds: crate::shading::seam_welds(&mesh.positions, &mesh.triangles),
        })
    }
}

/// A mesh with an optional animation, sampled frame by frame.
#[derive(Debug)]
pub struct Track {
    /// The file it came from (None for generated meshes).
    pub path: Option<PathBuf>,
    pub label: String,
    pub topology: Arc<Topology>,
    sampler: RigSampler,
    /// Scratch for the rig weights of a frame.
    weights: Vec<f32>,
    /// Frames from a live stream instead of the sampler's (`faceret live --view`).
    live: Option<LiveSide>,
}

/// One side of a live feed: the source's frames or the target's.
#[derive(Debug, Clone)]
pub struct LiveSide {
    pub feed: Arc<LiveFeed>,
    pub target: bool,
}

impl Track {
    /// Loads a mesh or animation file; its first animation plays (none: the mesh stands still).
    pub fn load(path: &Path) -> anyhow::Result<Track> {
        refuse_bundle(path)?;
        // faceret's errors name the file and the problem (and their cause): keep them flat.
        let scene = faceret::io::load_scene(path, faceret::io::DEFAULT_FPS).map_err(flat)?;
        let Some(mesh) = scene.mesh else {
            bail!(
                "{}: holds no mesh (a Live Link Face CSV needs a rig: retarget it with \
                 `faceret run RIG --curves CSV` first)",
                path.display()
            );
        };
        Track::new(
            Some(path.to_path_buf()),
            file_label(path),
            mesh,
            scene.animations.into_iter().next(),
        )
        .with_context(|| format!("cannot play {}", path.display()))
    }

    /// Loads the bundle's character `wanted` out of a file as `faceret run` picks it
    /// ([`read_character`]): the whole file when it is the character, else its mesh that is
    /// (one mesh of a whole avatar); its first animation plays. Returns what was picked, for
    /// the user.
    pub fn load_character(path: &Path, wanted: &Wanted) -> anyhow::Result<(Track, Vec<String>)> {
        refuse_bundle(path)?;
        let take = read_character(&SourceSpec::new(path), wanted).map_err(flat)?;
        let track = Track::new(
            Some(path.to_path_buf()),
            file_label(path),
            take.mesh,
            take.animation,
        )
        .with_context(|| format!("cannot play {}", path.display()))?;
        Ok((track, take.notes))
    }

    /// A track from a mesh and an animation (checked against each other).
    pub fn new(
        path: Option<PathBuf>,
        label: String,
        rig: Mesh,
        animation: Option<Animation>,
    ) -> anyhow::Result<Track> {
        rig.validate(&label)?;
        let topology = Topology::of(&rig);
        let sampler = match animation.filter(|a| a.frame_count() > 0) {
            Some(a) => RigSampler::new(&label, rig, a).map_err(flat)?,
            None => RigSampler::still(rig),
        };
        Ok(Track {
            path,
            label,
            topology,
            sampler,
            weights: Vec::new(),
            live: None,
        })
    }

    /// A track playing one side of a live feed on `rig` (its rest pose until frames come).
    pub fn live(label: String, rig: Mesh, side: LiveSide) -> anyhow::Result<Track> {
        let mut track = Track::new(None, label, rig, None)?;
        track.live = Some(side);
        Ok(track)
    }

    /// The mesh at rest.
    pub fn rig(&self) -> &Mesh {
        self.sampler.rig()
    }

    pub fn vertex_count(&self) -> usize {
        self.rig().vertex_count()
    }

    /// Frames to play (1 for a still mesh).
    pub fn frame_count(&self) -> usize {
        match &self.live {
            Some(l) => l.feed.len().max(1),
            None => self.sampler.frame_count().max(1),
        }
    }

    pub fn fps(&self) -> f32 {
        match &self.live {
            Some(l) => l.feed.fps(),
            None => self
                .sampler
                .animation()
                .map_or(faceret::io::DEFAULT_FPS, |a| a.fps),
        }
    }

    /// The positions of `frame` (clamped to the last frame) into `out`.
    pub fn fill(&mut self, frame: usize, out: &mut Vec<[f32; 3]>) {
        match &self.live {
            Some(l) => {
                let last = l.feed.len().saturating_sub(1);
                if !l.feed.copy(frame.min(last), l.target, out) {
                    out.clear();
                    out.extend_from_slice(&self.sampler.rig().positions);
                }
            }
            None => self.sampler.frame_into(frame, &mut self.weights, out),
        }
    }
}

/// The 88 landmarks of a mesh and, when they can be computed, its landmark regions.
#[derive(Debug, Clone)]
pub struct Landmarks {
    /// The landmark file (None when they came from a bundle already checked, or the editor).
    pub path: Option<PathBuf>,
    pub indices: Vec<u32>,
    /// Region of each vertex (the pooling tables' assignment), or why there is none.
    pub regions: Result<Vec<u32>, String>,
}

impl Landmarks {
    /// The vertex count of the mesh these landmarks were checked against.
    pub fn regions_len(&self) -> usize {
        match &self.regions {
            Ok(r) => r.len(),
            Err(_) => usize::MAX,
        }
    }

    /// Landmarks from a file, checked against the mesh's rest `positions`.
    pub fn load(path: &Path, rig: &Mesh) -> anyhow::Result<Landmarks> {
        let file = LandmarkFile::load(path).map_err(flat)?;
        let indices = file
            .landmarks88(&rig.positions, &path.display().to_string())
            .map_err(flat)?;
        Ok(Landmarks::from_indices(
            Some(path.to_path_buf()),
            indices,
            rig,
        ))
    }

    /// From 88 indices known to be valid for `rig`; the regions are computed here.
    pub fn from_indices(path: Option<PathBuf>, indices: Vec<u32>, rig: &Mesh) -> Landmarks {
        let regions = PoolingTables::compute(&rig.positions, &rig.edges(), &indices)
            .map(|t| t.assignment)
            .map_err(|e| e.to_string());
        Landmarks {
            path,
            indices,
            regions,
        }
    }

    /// From tables already computed (a bundle's).
    pub fn from_tables(path: Option<PathBuf>, tables: &PoolingTables) -> Landmarks {
        Landmarks {
            path,
            indices: tables.landmarks.clone(),
            regions: Ok(tables.assignment.clone()),
        }
    }
}

/// A bundle folder is opened as a bundle, not as a mesh.
fn refuse_bundle(path: &Path) -> anyhow::Result<()> {
    if path.is_dir() && path.join(faceret::bundle::MANIFEST).is_file() {
        bail!(
            "{}: this is a model bundle; open it as a bundle (--model)",
            path.display()
        );
    }
    Ok(())
}

/// A file's name, for labels.
pub fn file_label(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// A library error as one line (its message already names the file and the cause).
pub fn flat(e: faceret::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// The landmark file that goes with `mesh_path` when none is given: `PREFIX_landmarks.json`
/// in the same folder, where the mesh's file name starts with `PREFIX_` (so
/// `source_test_anim.glb` finds `source_landmarks.json`), trying the longest prefix first.
pub fn sibling_landmarks(mesh_path: &Path) -> Option<PathBuf> {
    let dir = mesh_path.parent()?;
    let stem = mesh_path.file_stem()?.to_str()?;
    let parts: Vec<&str> = stem.split('_').collect();
    (1..=parts.len()).rev().find_map(|n| {
        let candidate = dir.join(format!("{}_landmarks.json", parts[..n].join("_")));
        candidate.is_file().then_some(candidate)
    })
}

/// What a file opened from the menu or dropped on the window is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileRole {
    Source,
    Bundle,
    Retargeted,
    GroundTruth,
    SourceLandmarks,
    TargetLandmarks,
}

impl FileRole {
    pub const ALL: [FileRole; 6] = [
        FileRole::Source,
        FileRole::Bundle,
        FileRole::Retargeted,
        FileRole::GroundTruth,
        FileRole::SourceLandmarks,
        FileRole::TargetLandmarks,
    ];

    pub fn label(self) -> &'static str {
        match self {
            FileRole::Source => "source animation",
            FileRole::Bundle => "model bundle (folder)",
            FileRole::Retargeted => "retargeted output",
            FileRole::GroundTruth => "ground truth",
            FileRole::SourceLandmarks => "source landmarks",
            FileRole::TargetLandmarks => "target landmarks",
        }
    }

    /// A first guess from the path: a folder with faceret.json is a bundle, `.json` files
    /// are landmarks (the target's when the name says so), names with `gt`/`truth` are
    /// ground truth, names with `retarget`/`out` are outputs, anything else a source.
    pub fn guess(path: &Path) -> FileRole {
        if path.is_dir() && path.join(faceret::bundle::MANIFEST).is_file() {
            return FileRole::Bundle;
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let words: Vec<&str> = name
            .split(|c: char| !c.is_ascii_alphanumeric())
            .filter(|w| !w.is_empty())
            .collect();
        let has = |w: &str| words.contains(&w);
        if name.ends_with(".json") {
            if has("target") || has("b") {
                FileRole::TargetLandmarks
            } else {
                FileRole::SourceLandmarks
            }
        } else if has("gt") || name.contains("truth") {
            FileRole::GroundTruth
        } else if name.contains("retarget") || has("out") || has("output") {
            FileRole::Retargeted
        } else {
            FileRole::Source
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faceret::{AnimationData, MorphTarget};

    fn quad() -> Mesh {
        Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            morph_targets: vec![MorphTarget {
                name: "lift".into(),
                deltas: vec![[0.0, 0.0, 1.0]; 4],
            }],
            ..Mesh::default()
        }
    }

    #[test]
    fn weights_tracks_blend_and_clamp_the_frame() {
        let anim = Animation {
            name: "a".into(),
            fps: 24.0,
            data: AnimationData::Weights {
                names: vec!["lift".into()],
                values: vec![0.0, 0.5, 1.0],
            },
        };
        let mut t = Track::new(None, "quad".into(), quad(), Some(anim)).unwrap();
        assert_eq!((t.frame_count(), t.fps()), (3, 24.0));
        assert_eq!(t.topology.edges.len(), 5);
        let mut out = Vec::new();
        t.fill(1, &mut out);
        assert!(out.iter().all(|p| p[2] == 0.5));
        t.fill(99, &mut out);
        assert!(out.iter().all(|p| p[2] == 1.0));
    }

    #[test]
    fn shapes_tracks_and_still_meshes() {
        let mut frames = Vec::new();
        for f in 0..2 {
            frames.extend(quad().positions.iter().map(|p| [p[0], p[1], f as f32]));
        }
        let anim = Animation {
            name: "s".into(),
            fps: 30.0,
            data: AnimationData::Shapes {
                vertex_count: 4,
                positions: frames,
            },
        };
        let mut t = Track::new(None, "q".into(), quad(), Some(anim.clone())).unwrap();
        let mut out = Vec::new();
        t.fill(1, &mut out);
        assert_eq!(out[2], [1.0, 1.0, 1.0]);
        let mut still = Track::new(None, "q".into(), quad(), None).unwrap();
        assert_eq!(still.frame_count(), 1);
        still.fill(5, &mut out);
        assert_eq!(out, quad().positions);
        // Frames of another size are refused.
        let mut small = quad();
        small.positions.pop();
        small.triangles.pop();
        small.morph_targets.clear();
        let err = Track::new(None, "q".into(), small, Some(anim)).unwrap_err();
        assert!(err.to_string().contains("4 vertices"), "{err}");
    }

    #[test]
    fn the_demo_files_load_with_their_landmarks() {
        let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo");
        let src = demo.join("source_test_anim.glb");
        let mut t = Track::load(&src).unwrap();
        assert_eq!(t.vertex_count(), 3311);
        assert_eq!(t.frame_count(), 90);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        t.fill(0, &mut a);
        t.fill(45, &mut b);
        assert_ne!(a, b, "the test animation moves");
        let lm_path = sibling_landmarks(&src).unwrap();
        assert_eq!(lm_path.file_name().unwrap(), "source_landmarks.json");
        let lm = Landmarks::load(&lm_path, t.rig()).unwrap();
        assert_eq!(lm.indices.len(), 88);
        let regions = lm.regions.unwrap();
        assert_eq!(regions.len(), 3311);
        assert!(regions.iter().all(|&r| r < 88));
        assert_eq!(
            sibling_landmarks(&demo.join("target_test_gt.glb"))
                .unwrap()
                .file_name()
                .unwrap(),
            "target_landmarks.json"
        );
        assert_eq!(sibling_landmarks(&demo.join("nothing.glb")), None);
    }

    #[test]
    fn bad_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("broken.glb");
        std::fs::write(&bad, b"not a glb").unwrap();
        let err = format!("{:#}", Track::load(&bad).unwrap_err());
        assert!(err.contains("broken.glb"), "{err}");
        let csv = dir.path().join("take.csv");
        std::fs::write(&csv, b"Timecode,BlendShapeCount\n").unwrap();
        assert!(Track::load(&csv).is_err());
        let lm = dir.path().join("lm.json");
        std::fs::write(&lm, br#"{"scheme":"ibug68","indices":[1,2]}"#).unwrap();
        let err = Landmarks::load(&lm, &quad()).unwrap_err().to_string();
        assert!(err.contains("lm.json"), "{err}");
    }

    #[test]
    fn roles_are_guessed_from_names() {
        let g = |s: &str| FileRole::guess(Path::new(s));
        assert_eq!(g("models/demo/target_test_gt.glb"), FileRole::GroundTruth);
        assert_eq!(g("anim_retargeted.glb"), FileRole::Retargeted);
        assert_eq!(g("take_out.glb"), FileRole::Retargeted);
        assert_eq!(g("source_test_anim.glb"), FileRole::Source);
        assert_eq!(g("target_landmarks.json"), FileRole::TargetLandmarks);
        assert_eq!(g("b_landmarks.json"), FileRole::TargetLandmarks);
        assert_eq!(g("a_landmarks.json"), FileRole::SourceLandmarks);
        for r in FileRole::ALL {
            assert!(!r.label().is_empty());
        }
    }
}
