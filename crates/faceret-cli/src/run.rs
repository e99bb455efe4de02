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
//! [`faceret::workflow::target::TargetRig`]. This module only orchestrates: the forms live in
//! the library.

mod frames;
mod outputs;
mod passes;
mod report;
mod source;
mod write;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use faceret::bundle::Character;
use faceret::output::units::{character_units, parse_units, Units};
use faceret::output::{curves, exact};
use faceret::workflow::part::Wanted;
use faceret::workflow::target::{TargetRig, TargetSpec};
use faceret::{Backend, Direction, RetargetOptions, Retargeter};

use outputs::{guard_outputs, plan, Form, Plan};
use passes::{retarget, Results};
use report::{file_size, fit_lines};
use source::load_source;
use write::{write_glb_output, GlbAnimation};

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
    let batch = check_arguments(args)?;
    let given_units = args.units.as_deref().map(parse_units).transpose()?;
    let (mut engine, model) = open_engine(args, batch)?;
    let source = read_source(args, &engine, &model)?;
    let target = engine.target().clone();
    let units = target_units(&engine, given_units, args.reverse, &target)?;
    let rig = open_target(args, &target)?;
    if let TargetRig::File {
        note: Some(note), ..
    } = &rig
    {
        crate::emit(&format!("note: --target-rig: {note}\n"))?;
    }
    let rig_targets = rig.targets();
    let plan = plan(args, &rig, &rig_targets)?;
    let (n, vo) = (source.count, engine.target_vertex_count());
    if plan.form == Form::Exact {
        exact::check_limits(n, vo, source.fps).map_err(|e| exact_limit_error(args, e))?;
    }
    guard_outputs(args, &model, &engine, &rig, &plan, n)?;
    let mut results = retarget(
        args,
        &mut engine,
        &source,
        batch,
        &target.rest,
        &rig_targets,
        &plan,
    )?;
    let mut lines = run_lines(args, &engine, &model, &source, &target, &results);
    lines.extend(fit_lines(args, &rig, &results, &units));
    let outputs = Written {
        rig: &rig,
        plan: &plan,
        source: &source,
        target: &target,
    };
    lines.extend(write_outputs(args, &outputs, &mut results)?);
    lines.push(format!("total {:.2} s", started.elapsed().as_secs_f64()));
    crate::emit(&(lines.join("\n") + "\n"))
}

/// B's rig (`--into`, `--target-rig`, `--part`), with what was noted on the way printed.
fn open_target(args: &RunArgs, target: &Character) -> Result<TargetRig> {
    let spec = TargetSpec {
        into: args.into.as_deref(),
        target_rig: args.target_rig.as_deref(),
        part: args.part.as_deref(),
    };
    let mut notes = Vec::new();
    let rig = TargetRig::open(target, &spec, &mut notes);
    for note in notes {
        crate::emit(&format!("note: {note}\n"))?;
    }
    Ok(rig?)
}

/// The take, as frames of the bundle's input character (picked out of the file), with its
/// notes and curve bindings printed.
fn read_source(args: &RunArgs, engine: &Retargeter, model: &Path) -> Result<source::Source> {
    let expected = engine.source_vertex_count();
    let c = engine.source();
    let bundle_file = format!("'{}', {}", c.name, c.rest_path.display());
    let wanted = Wanted {
        what: if args.reverse {
            "target character"
        } else {
            "source character"
        },
        rest: &c.rest.positions,
        bundle_file: &bundle_file,
        option: "--source-part",
    };
    let source = load_source(args, &wanted)?;
    if source.vertex_count != expected {
        bail!(
            "{}: {} vertices, but the bundle {} expects {expected}",
            args.input.display(),
            source.vertex_count,
            model.display()
        );
    }
    announce_source(args, &source)?;
    Ok(source)
}

/// The output character's length unit: `--units`, the manifest's, or read off the face.
fn target_units(
    engine: &Retargeter,
    given: Option<f64>,
    reverse: bool,
    target: &Character,
) -> Result<Units> {
    character_units(
        given,
        &engine.bundle().manifest,
        if reverse { "a" } else { "b" },
        &target.rest.positions,
        &target.landmarks,
    )
    .map_err(|e| match e {
        // a unit the manifest gives is the manifest's problem: name the file
        faceret::Error::Invalid { context, message } if context == "bundle manifest" => {
            let manifest = engine.bundle().dir.join(faceret::bundle::MANIFEST);
            anyhow::anyhow!("{}: {message}", manifest.display())
        }
        other => other.into(),
    })
}

/// What was retargeted with what, and how fast.
fn run_lines(
    args: &RunArgs,
    engine: &Retargeter,
    model: &Path,
    source: &source::Source,
    target: &Character,
    results: &Results,
) -> Vec<String> {
    let (n, vo) = (source.count, engine.target_vertex_count());
    vec![
        format!(
            "retargeted {n} frames at {} fps ({:.2} s) of {} ({} vertices) onto '{}' ({vo} \
             vertices) with {}",
            source.fps,
            (n.saturating_sub(1)) as f32 / source.fps,
            args.input.display(),
            engine.source_vertex_count(),
            target.name,
            model.display()
        ),
        format!(
            "inference: {:.3} ms per frame ({}), {} pass{} over the take",
            1e3 * results.infer_secs / (n * results.passes.max(1)) as f64,
            engine.describe(),
            results.passes,
            if results.passes == 1 { "" } else { "es" }
        ),
    ]
}

/// What the outputs are written from.
struct Written<'a> {
    rig: &'a TargetRig,
    plan: &'a Plan,
    source: &'a source::Source,
    target: &'a Character,
}

/// Writes the GLB and the curves (the OBJ frames were written while retargeting); returns a
/// line for each output.
fn write_outputs(args: &RunArgs, w: &Written, results: &mut Results) -> Result<Vec<String>> {
    let (n, plan) = (w.source.count, w.plan);
    let mut lines = Vec::new();
    if plan.write_glb {
        let animation = GlbAnimation {
            name: &animation_name(&w.source.name),
            fps: w.source.fps,
            frames: n,
            rest: &w.target.rest,
        };
        lines.push(write_glb_output(
            w.rig,
            plan.form,
            results,
            &animation,
            &plan.glb_path,
        )?);
        lines.push(format!(
            "wrote {} ({})",
            plan.glb_path.display(),
            file_size(&plan.glb_path)
        ));
    }
    if let Some(csv) = &args.curves_out {
        let fit = results.fit.as_ref().context("the rig fit is missing")?;
        curves::write_livelink_csv(csv, &fit.target_names, &fit.weights, w.source.fps)?;
        let arkit = fit
            .target_names
            .iter()
            .filter(|t| curves::arkit_name(t).is_some())
            .count();
        lines.push(format!(
            "wrote {} ({n} frames; {arkit} of {} targets under ARKit names)",
            csv.display(),
            fit.target_names.len()
        ));
    }
    if let Some(dir) = &args.obj_seq {
        lines.push(format!("wrote {n} OBJ frames to {}", dir.display()));
    }
    Ok(lines)
}

/// The exact form's limit counts the frames as sampled: a glTF take is sampled at `--fps` (30
/// by default), not at the rate it was keyed at, which the error must say.
fn exact_limit_error(args: &RunArgs, e: faceret::Error) -> anyhow::Error {
    let sampled = args.curves.is_none()
        && args.fps.is_none()
        && args
            .input
            .extension()
            .and_then(|x| x.to_str())
            .is_some_and(|x| x.eq_ignore_ascii_case("glb") || x.eq_ignore_ascii_case("gltf"));
    if !sampled {
        return e.into();
    }
    anyhow::anyhow!(
        "{e} ({}: a glTF animation is sampled at {} fps unless --fps gives its own rate; a \
         take keyed at 24 fps has a fifth fewer frames with --fps 24)",
        args.input.display(),
        faceret::io::DEFAULT_FPS
    )
}

/// Checks the numeric arguments; returns the batch size.
fn check_arguments(args: &RunArgs) -> Result<usize> {
    let batch = args.batch.unwrap_or(match args.backend {
        Backend::Native | Backend::Auto => 8,
        _ => 64,
    });
    if !(1..=faceret::retarget::MAX_BATCH).contains(&batch) {
        bail!(
            "--batch {batch}: frames per inference call must be 1 to {}",
            faceret::retarget::MAX_BATCH
        );
    }
    if let Some(threads) = args.threads {
        if !(1..=faceret::retarget::MAX_THREADS).contains(&threads) {
            bail!(
                "--threads {threads}: inference threads must be 1 to {}",
                faceret::retarget::MAX_THREADS
            );
        }
    }
    if args.components == 0 {
        bail!("--components must be at least 1");
    }
    if !(args.smooth.is_finite() && args.smooth >= 0.0) {
        bail!("--smooth must be a number ≥ 0, not {}", args.smooth);
    }
    Ok(batch)
}

fn open_engine(args: &RunArgs, batch: usize) -> Result<(Retargeter, PathBuf)> {
    let model = resolve_model(args.model.as_deref())?;
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
            .min(faceret::retarget::MAX_THREADS)
    });
    let options = RetargetOptions {
        backend: args.backend,
        threads,
        direction: if args.reverse {
            Direction::BToA
        } else {
            Direction::AToB
        },
        max_batch: batch,
    };
    let engine = Retargeter::load(&model, options)
        .with_context(|| format!("cannot load the model bundle {}", model.display()))?;
    Ok((engine, model))
}

/// Prints the source's notes and how its curves bound (with --curves, or when some did not);
/// `--strict` refuses unbound curves.
fn announce_source(args: &RunArgs, source: &source::Source) -> Result<()> {
    let mut early: Vec<String> = source.notes.iter().map(|n| format!("note: {n}")).collect();
    if let Some(report) = &source.binding {
        if args.curves.is_some() || !report.unbound.is_empty() {
            early.extend(report.lines());
        }
        if args.strict && !report.unbound.is_empty() {
            crate::emit(&(early.join("\n") + "\n"))?;
            bail!(
                "--strict: {} curve(s) drive no morph target of {}: {}",
                report.unbound.len(),
                args.input.display(),
                report.unbound.join(", ")
            );
        }
    }
    if early.is_empty() {
        return Ok(());
    }
    crate::emit(&(early.join("\n") + "\n"))
}

fn animation_name(source: &str) -> String {
    if source.is_empty() {
        "retargeted".to_string()
    } else {
        format!("{source}_retargeted")
    }
}
