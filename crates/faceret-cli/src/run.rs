//! `faceret run`: retarget an animation of the bundle's source character onto its target.
//!
//! Input: the source character with its animation — a glTF/GLB morph-target animation, a
//! folder of OBJ frames, or a rig plus a Live Link Face CSV (`--curves`). Output, in one of the
//! forms of [`faceret::output`]: B's own rig and weights (`--rig`, the default when B has morph
//! targets), a compact principal-component form (`--compact`, the default otherwise), or one
//! morph target per frame (`--exact`, limited); written as B's GLB or into the user's avatar
//! (`--into`); and/or an OBJ per frame (`--obj-seq`) and the rig's weights as a Live Link Face
//! CSV (`--curves-out`). Frames stream through the engine in batches; no form keeps the whole
//! take's vertices in memory (the exact form's limit bounds it). The input, a `--curves` rig
//! and `--target-rig` may be whole avatars: the mesh that is the bundle's character is picked
//! as `faceret-train fit` picks it ([`faceret::workflow::part`]), and B's rig is a
//! [`faceret::workflow::target::TargetRig`].
//!
//! The run itself is the library's ([`faceret::workflow::plan::RunPlan`]): this module parses
//! the arguments into [`RunOptions`], builds the plan, executes it and prints — the notes as
//! they come, a progress bar per pass over the take, the report's lines and the total time.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use faceret::workflow::events::RunEvents;
use faceret::workflow::options::{Form, RunOptions};
use faceret::workflow::plan::RunPlan;
use faceret::Backend;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Args)]
pub struct RunArgs {
    /// The source character with its animation: a .glb/.gltf with a morph-target animation, a
    /// folder of .obj frames, or (with --curves) a rig with morph targets (.glb/.gltf/.obj).
    /// It may be a whole avatar: the mesh that is the bundle's source character is used.
    input: PathBuf,
    /// The input's mesh that is the source character, by glTF mesh or node name, OBJ object or
    /// group, or material (default: the whole file when it has the character's vertex count,
    /// else the mesh whose vertices are the character's, else the one with the morph targets).
    #[arg(long, value_name = "NAME")]
    source_part: Option<String>,
    /// The model bundle (a folder with faceret.json). Default: $FACERET_MODELS/demo, else
    /// models/demo of the program's folder or a folder above it (never the current folder).
    #[arg(long)]
    model: Option<PathBuf>,
    /// The output GLB (default: next to the input, NAME_retargeted.glb; with --into, next to
    /// the avatar, AVATAR_animated.glb). Written unless only --obj-seq/--curves-out are given.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Also (or, without -o, only) write the retargeted frames as OBJ files into this folder.
    #[arg(long)]
    obj_seq: Option<PathBuf>,
    /// A Live Link Face CSV whose curves drive the input rig's morph targets; prints which
    /// curves bound to which targets.
    #[arg(long)]
    curves: Option<PathBuf>,
    /// With --curves: fail when a curve drives no morph target of the rig.
    #[arg(long, requires = "curves")]
    strict: bool,
    /// Output B's own morph targets with per-frame weights solved from the retargeted motion
    /// (bounded to [0, 1]); prints the fit's residual in mm. The default when B has targets.
    #[arg(long, group = "form")]
    rig: bool,
    /// Output a few principal-component morph targets (weights in [0, 1], plus an always-on
    /// offset target); prints the worst vertex error. The default when B has no targets.
    #[arg(long, group = "form")]
    compact: bool,
    /// Output one morph target per frame (every frame exactly; at most 1000 frames).
    #[arg(long, group = "form")]
    exact: bool,
    /// Principal components kept by the compact form.
    #[arg(long, default_value_t = 16)]
    components: usize,
    /// Temporal smoothing of the rig weights (0: none; 1 weighs a unit change of a weight like
    /// an average target's full-weight fit error).
    #[arg(long, default_value_t = 0.0)]
    smooth: f64,
    /// B's rig and mesh to write on, instead of the bundle's b_rest.glb: a file with B's mesh
    /// (in any scale and placement; in an avatar, the mesh --part names or the one that is B)
    /// with its morph targets. Every form is written on its mesh, in its space.
    #[arg(long, conflicts_with = "into")]
    target_rig: Option<PathBuf>,
    /// Write the rig's weights as a Live Link Face CSV (ARKit column names where B's targets
    /// have ARKit names).
    #[arg(long)]
    curves_out: Option<PathBuf>,
    /// The user's avatar (.glb/.gltf): write all of it with the animation added to its face
    /// mesh (the mesh whose vertices are the bundle's B).
    #[arg(long)]
    into: Option<PathBuf>,
    /// With --into or --target-rig: B's mesh in that file, by mesh or node name (--into also
    /// takes MESH#PRIMITIVE; --target-rig also OBJ objects, groups and materials).
    #[arg(long, visible_alias = "target-part", value_name = "NAME")]
    part: Option<String>,
    /// B's mesh unit for errors printed in mm: m, cm, mm, in or metres per unit (default: the
    /// bundle manifest's `units`, else read off the face: brow middle to chin under 1 unit is
    /// metres, up to 60 centimetres, more millimetres).
    #[arg(long)]
    units: Option<String>,
    /// Inference backend: auto (native, else ort when the native backend does not run the
    /// graph), native (faceret's own executor, the fastest on every bundle measured), ort (ONNX
    /// Runtime) or tract (pure Rust, needs a build with the `tract` feature).
    #[arg(long, default_value = "auto", value_parser = parse_backend)]
    backend: Backend,
    /// Frame rate: how often a glTF animation is sampled, and the rate of an OBJ sequence.
    #[arg(long)]
    fps: Option<f32>,
    /// Which glTF animation to retarget (name or index; default the first).
    #[arg(long)]
    animation: Option<String>,
    /// Retarget from the bundle's character B to A instead.
    #[arg(long)]
    reverse: bool,
    /// Inference threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Frames per inference call (default: 64 for ort and tract, whose per-call overhead
    /// batching amortises; 8 for native and auto, as native gains little from batching and its
    /// buffers grow with the batch).
    #[arg(long)]
    batch: Option<usize>,
}

pub fn parse_backend(s: &str) -> std::result::Result<Backend, String> {
    s.parse::<Backend>().map_err(|e| e.to_string())
}

/// The bundle folder: `--model`, else the demo bundle found at run time ([`crate::locate`]).
pub fn resolve_model(model: Option<&Path>) -> Result<PathBuf> {
    match model {
        Some(m) => Ok(m.to_path_buf()),
        None => crate::locate::demo_bundle(),
    }
}

pub fn run(args: &RunArgs) -> Result<()> {
    let started = Instant::now();
    let options = run_options(args);
    // The numbers are checked before the bundle is looked for: a typo costs nothing.
    options.check()?;
    let model = resolve_model(args.model.as_deref())?;
    let mut terminal = Terminal { bar: None };
    let plan = RunPlan::open(options, &model, &mut terminal)?;
    let report = plan.execute(&mut terminal)?;
    let mut lines = report.lines;
    lines.push(format!("total {:.2} s", started.elapsed().as_secs_f64()));
    crate::emit(&(lines.join("\n") + "\n"))
}

/// The library's options from the command line (the bundle is resolved apart).
fn run_options(args: &RunArgs) -> RunOptions {
    let form = if args.rig {
        Some(Form::Rig)
    } else if args.compact {
        Some(Form::Compact)
    } else if args.exact {
        Some(Form::Exact)
    } else {
        None
    };
    RunOptions {
        input: args.input.clone(),
        source_part: args.source_part.clone(),
        output: args.output.clone(),
        obj_seq: args.obj_seq.clone(),
        curves: args.curves.clone(),
        strict: args.strict,
        form,
        components: args.components,
        smooth: args.smooth,
        target_rig: args.target_rig.clone(),
        curves_out: args.curves_out.clone(),
        into: args.into.clone(),
        part: args.part.clone(),
        units: args.units.clone(),
        backend: args.backend,
        fps: args.fps,
        animation: args.animation.clone(),
        reverse: args.reverse,
        threads: args.threads,
        batch: args.batch,
    }
}

/// The run's events on the terminal: notes on stdout as they come, a progress bar on stderr
/// per pass (indicatif draws it only on a terminal).
struct Terminal {
    bar: Option<ProgressBar>,
}

impl RunEvents for Terminal {
    fn say(&mut self, text: &str) -> faceret::Result<()> {
        crate::emit(text).map_err(|e| faceret::Error::request(e.to_string()))
    }

    fn pass_started(&mut self, what: &str, frames: usize) {
        let bar = ProgressBar::new(frames as u64);
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames ({per_sec}, {eta})")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_message(what.to_string());
        self.bar = Some(bar);
    }

    fn pass_progress(&mut self, done: usize) {
        if let Some(bar) = &self.bar {
            bar.set_position(done as u64);
        }
    }

    fn pass_finished(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}
