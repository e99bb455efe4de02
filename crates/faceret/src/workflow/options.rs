//! What a run is asked to do, as plain data: the options of `faceret run` without their
//! command line ([`RunOptions`]), the output form asked for ([`Form`]), and the checks of the
//! numbers before anything is read ([`RunOptions::check`]). A front end fills them from its
//! own arguments; the messages name the `faceret run` options they come from.

use std::path::PathBuf;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::output::units::parse_units;

/// The output forms of the GLB.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Form {
    /// B's own morph targets with per-frame weights (`--rig`).
    Rig,
    /// A few principal-component morph targets (`--compact`).
    Compact,
    /// One morph target per frame (`--exact`).
    Exact,
}

/// The options of a run (`faceret run --help` says what each does).
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The source character with its animation (a whole avatar is fine: the character's mesh
    /// is picked), a folder of OBJ frames, or with `curves` a rig.
    pub input: PathBuf,
    /// The input's mesh that is the source character (`--source-part`).
    pub source_part: Option<String>,
    /// The output GLB (`-o`; default beside the input, or beside the avatar with `into`).
    pub output: Option<PathBuf>,
    /// A folder for one OBJ per retargeted frame (`--obj-seq`).
    pub obj_seq: Option<PathBuf>,
    /// A Live Link Face CSV driving the input rig (`--curves`).
    pub curves: Option<PathBuf>,
    /// With `curves`: fail when a curve drives no morph target (`--strict`).
    pub strict: bool,
    /// The form asked for; `None`: B's rig when it has morph targets, else compact.
    pub form: Option<Form>,
    /// Principal components of the compact form (`--components`).
    pub components: usize,
    /// Temporal smoothing of the rig weights (`--smooth`).
    pub smooth: f64,
    /// B's rig and mesh to write on instead of the bundle's (`--target-rig`).
    pub target_rig: Option<PathBuf>,
    /// The rig's weights as a Live Link Face CSV (`--curves-out`).
    pub curves_out: Option<PathBuf>,
    /// The user's avatar to write the animation into (`--into`).
    pub into: Option<PathBuf>,
    /// B's mesh in `into` or `target_rig` (`--part`).
    pub part: Option<String>,
    /// B's mesh unit (`--units`: m, cm, mm, in or metres per unit).
    pub units: Option<String>,
    pub backend: Backend,
    /// Frame rate of a glTF take's sampling and of an OBJ sequence (`--fps`).
    pub fps: Option<f32>,
    /// Which glTF animation (`--animation`: name or index).
    pub animation: Option<String>,
    /// Retarget from B to A (`--reverse`).
    pub reverse: bool,
    /// Inference threads (default: all cores, at most [`crate::retarget::MAX_THREADS`]).
    pub threads: Option<usize>,
    /// Frames per inference call (default: 8 for native and auto, 64 otherwise).
    pub batch: Option<usize>,
}

impl RunOptions {
    /// A run of `input` with every option at its default.
    pub fn new(input: impl Into<PathBuf>) -> RunOptions {
        RunOptions {
            input: input.into(),
            source_part: None,
            output: None,
            obj_seq: None,
            curves: None,
            strict: false,
            form: None,
            components: 16,
            smooth: 0.0,
            target_rig: None,
            curves_out: None,
            into: None,
            part: None,
            units: None,
            backend: Backend::Auto,
            fps: None,
            animation: None,
            reverse: false,
            threads: None,
            batch: None,
        }
    }

    /// Checks the numeric options and `units` (before any file is read, so a typo costs
    /// nothing); returns what they come to.
    pub fn check(&self) -> Result<Checked> {
        let batch = self.batch.unwrap_or(match self.backend {
            Backend::Native | Backend::Auto => 8,
            _ => 64,
        });
        if !(1..=crate::retarget::MAX_BATCH).contains(&batch) {
            return Err(Error::request(format!(
                "--batch {batch}: frames per inference call must be 1 to {}",
                crate::retarget::MAX_BATCH
            )));
        }
        if let Some(threads) = self.threads {
            if !(1..=crate::retarget::MAX_THREADS).contains(&threads) {
                return Err(Error::request(format!(
                    "--threads {threads}: inference threads must be 1 to {}",
                    crate::retarget::MAX_THREADS
                )));
            }
        }
        if self.components == 0 {
            return Err(Error::request("--components must be at least 1"));
        }
        if !(self.smooth.is_finite() && self.smooth >= 0.0) {
            return Err(Error::request(format!(
                "--smooth must be a number ≥ 0, not {}",
                self.smooth
            )));
        }
        // The command line refuses the pair itself; a library caller learns it here rather
        // than seeing one of the two silently win.
        if self.into.is_some() && self.target_rig.is_some() {
            return Err(Error::request(
                "--into writes on the avatar's face mesh and --target-rig on a rig file: give \
                 one of them",
            ));
        }
        let units = self.units.as_deref().map(parse_units).transpose()?;
        Ok(Checked { batch, units })
    }

    /// The inference threads: the option, else every core up to the engine's limit.
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
                .min(crate::retarget::MAX_THREADS)
        })
    }
}

/// What the options come to once checked.
#[derive(Debug, Clone, Copy)]
pub struct Checked {
    /// Frames per inference call.
    pub batch: usize,
    /// B's metres per unit, when `units` gives it.
    pub units: Option<f64>,
}
