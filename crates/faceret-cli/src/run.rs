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
//! as `faceret-train fit` picks it ([`part`]). This module only orchestrates: the forms live in
//! the library.

mod frames;
pub(crate) mod part;
pub(crate) mod source;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use faceret::io::gltf_write::{
    normal_offsets, vertex_normals, write_glb, write_glb_with, TargetNormals,
};
use faceret::output::compact::{compact, Compact};
use faceret::output::guard::OutputGuard;
use faceret::output::into::{write_into, Avatar, FaceMesh, IntoAnimation, IntoForm};
use faceret::output::rig::{RigFit, RigOptions, RigSolver};
use faceret::output::similarity::{Similarity, SimilarityFit};
use faceret::output::stats::ErrorStats;
use faceret::output::units::{character_units, parse_units, Units};
use faceret::output::{curves, exact, obj, FrameSource};
use faceret::{
    Animation, AnimationData, Backend, Direction, Mesh, MorphTarget, RetargetOptions, Retargeter,
};

use frames::EngineFrames;
use part::Wanted;
use source::load_source;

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

/// The output forms of the GLB.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Form {
    Rig,
    Compact,
    Exact,
}

/// The rig whose weights are solved: where its targets come from and how to write it.
enum TargetRig {
    /// The bundle's target rest mesh (with its targets).
    Bundle(Mesh),
    /// `--target-rig`: B's mesh in the file's own space, B's rest shape → it, its targets
    /// carried into B's space, and which mesh of the file it is (when it has several).
    File {
        mesh: Mesh,
        fit: SimilarityFit,
        in_b_space: Vec<MorphTarget>,
        note: Option<String>,
    },
    /// `--into`: the avatar's face mesh.
    Avatar(Box<(Avatar, FaceMesh)>),
}

impl TargetRig {
    /// The rig's morph targets in B's space.
    fn targets(&self) -> Vec<MorphTarget> {
        match self {
            TargetRig::Bundle(m) => m.morph_targets.clone(),
            TargetRig::File { in_b_space, .. } => in_b_space.clone(),
            TargetRig::Avatar(a) => a.1.targets_in_b_space(),
        }
    }

    /// The mesh a plain GLB is written on: `--target-rig`'s (in its file's space), else B's
    /// rest mesh; no parts.
    fn written_mesh(&self, bundle_rest: &Mesh) -> Mesh {
        let mesh = match self {
            TargetRig::File { mesh, .. } => mesh.clone(),
            _ => bundle_rest.clone(),
        };
        strip_parts(mesh)
    }

    /// B's space → the written mesh's, when it is not the bundle's.
    fn placement(&self) -> Option<&Similarity> {
        match self {
            TargetRig::File { fit, .. } => Some(&fit.similarity),
            _ => None,
        }
    }

    fn describe(&self) -> String {
        match self {
            TargetRig::Bundle(m) => format!(
                "the bundle's target rig ({} morph targets)",
                m.morph_targets.len()
            ),
            TargetRig::File { mesh, .. } => {
                format!("--target-rig ({} morph targets)", mesh.morph_targets.len())
            }
            TargetRig::Avatar(a) => format!(
                "the avatar's face mesh '{}' ({} morph targets)",
                a.1.name,
                a.1.placed.morph_targets.len()
            ),
        }
    }
}

pub fn run(args: &RunArgs) -> Result<()> {
    let started = Instant::now();
    let batch = check_arguments(args)?;
    let given_units = args.units.as_deref().map(parse_units).transpose()?;
    let (mut engine, model) = open_engine(args, batch)?;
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

    let target = engine.target().clone();
    let units = character_units(
        given_units,
        &engine.bundle().manifest,
        if args.reverse { "a" } else { "b" },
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
    })?;
    let rig = target_rig(args, &target)?;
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

    let mut lines = vec![format!(
        "retargeted {n} frames at {} fps ({:.2} s) of {} ({expected} vertices) onto '{}' ({vo} \
         vertices) with {}",
        source.fps,
        (n.saturating_sub(1)) as f32 / source.fps,
        args.input.display(),
        target.name,
        model.display()
    )];
    lines.push(format!(
        "inference: {:.3} ms per frame ({}), {} pass{} over the take",
        1e3 * results.infer_secs / (n * results.passes.max(1)) as f64,
        engine.describe(),
        results.passes,
        if results.passes == 1 { "" } else { "es" }
    ));
    lines.extend(fit_lines(args, &rig, &results, &units));
    if plan.write_glb {
        let animation = GlbAnimation {
            name: &animation_name(&source.name),
            fps: source.fps,
            frames: n,
            rest: &target.rest,
        };
        lines.push(write_glb_output(
            &rig,
            plan.form,
            &mut results,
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
        curves::write_livelink_csv(csv, &fit.target_names, &fit.weights, source.fps)?;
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
    lines.push(format!("total {:.2} s", started.elapsed().as_secs_f64()));
    crate::emit(&(lines.join("\n") + "\n"))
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

/// What the run writes.
struct Plan {
    form: Form,
    /// The rig weights are solved (the rig form, or --curves-out).
    needs_rig: bool,
    write_glb: bool,
    glb_path: PathBuf,
}

/// The form (flags, else B's rig when it has targets, else compact) and the outputs.
fn plan(args: &RunArgs, rig: &TargetRig, rig_targets: &[MorphTarget]) -> Result<Plan> {
    let form = if args.rig {
        Form::Rig
    } else if args.compact {
        Form::Compact
    } else if args.exact {
        Form::Exact
    } else if rig_targets.is_empty() {
        Form::Compact
    } else {
        Form::Rig
    };
    let needs_rig = form == Form::Rig || args.curves_out.is_some();
    if needs_rig && rig_targets.is_empty() {
        bail!(
            "{} has no morph targets to solve weights for; use --compact or --exact (or give \
             B's rig with --target-rig)",
            rig.describe()
        );
    }
    let write_glb = args.output.is_some() || (args.obj_seq.is_none() && args.curves_out.is_none());
    let glb_path = args.output.clone().unwrap_or_else(|| match &args.into {
        Some(avatar) => sibling(avatar, "_animated.glb"),
        None => sibling(&args.input, "_retargeted.glb"),
    });
    Ok(Plan {
        form,
        needs_rig,
        write_glb,
        glb_path,
    })
}

/// Refuses outputs over anything this run reads (bundle files, input frames, curves, rigs,
/// the avatar and its files), over each other, or over anything but a regular file.
fn guard_outputs(
    args: &RunArgs,
    model: &Path,
    engine: &Retargeter,
    rig: &TargetRig,
    plan: &Plan,
    frames: usize,
) -> Result<()> {
    let mut guard = OutputGuard::new();
    guard_program(&mut guard);
    guard.bundle(model);
    for c in [&engine.bundle().a, &engine.bundle().b] {
        for path in [&c.rest_path, &c.landmarks_path] {
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            guard.input(path, format!("the bundle's {name}"));
        }
    }
    if args.input.is_dir() {
        guard.folder(&args.input, "the input frame");
    } else {
        guard.input(&args.input, format!("the input {}", args.input.display()));
    }
    for (path, what) in [
        (&args.curves, "curves"),
        (&args.target_rig, "target rig"),
        (&args.into, "avatar"),
    ] {
        if let Some(p) = path {
            guard.input(p, format!("the {what} {}", p.display()));
        }
    }
    if let TargetRig::Avatar(a) = rig {
        for f in a.0.referenced_files() {
            guard.input(f, format!("the avatar's file {}", f.display()));
        }
    }
    if plan.write_glb {
        let gltf = plan
            .glb_path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("gltf"));
        if gltf {
            bail!(
                "{}: faceret writes binary glTF; give the output a .glb name",
                plan.glb_path.display()
            );
        }
        guard.output(&plan.glb_path, "output GLB")?;
    }
    if let Some(csv) = &args.curves_out {
        guard.output(csv, "--curves-out CSV")?;
    }
    if let Some(dir) = &args.obj_seq {
        let canonical = faceret::output::guard::canonical;
        if guard.is_input(dir) || canonical(dir) == canonical(&args.input) {
            bail!(
                "the OBJ output folder {} is the input; choose another --obj-seq",
                dir.display()
            );
        }
        for f in 0..frames {
            guard.output(&obj::frame_file(dir, f), "OBJ frame")?;
        }
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display()))?;
    }
    Ok(())
}

/// The running program and the ONNX Runtime library it loaded (or `ORT_DYLIB_PATH` names):
/// an output over either would replace code.
fn guard_program(guard: &mut OutputGuard) {
    if let Ok(exe) = std::env::current_exe() {
        guard.input(&exe, format!("the running program {}", exe.display()));
    }
    let named = faceret::locate::env_path("ORT_DYLIB_PATH").filter(|p| p.is_file());
    for lib in faceret::runtime::loaded_ort_library()
        .into_iter()
        .chain(named)
    {
        guard.input(&lib, format!("the ONNX Runtime library {}", lib.display()));
    }
}

/// What the passes over the take produced.
struct Results {
    fit: Option<RigFit>,
    compacted: Option<Compact>,
    /// The exact form's frames.
    kept: Vec<[f32; 3]>,
    passes: usize,
    infer_secs: f64,
}

/// Streams the take through the engine: the first pass writes the OBJ frames, solves the rig
/// and keeps the exact form's frames; the compact form then makes its own passes.
fn retarget(
    args: &RunArgs,
    engine: &mut Retargeter,
    source: &source::Source,
    batch: usize,
    rest: &Mesh,
    rig_targets: &[MorphTarget],
    plan: &Plan,
) -> Result<Results> {
    let (n, vo) = (source.count, engine.target_vertex_count());
    let mut solver = if plan.needs_rig {
        let options = RigOptions {
            smooth: args.smooth,
        };
        Some(RigSolver::new(&rest.positions, rig_targets, options)?)
    } else {
        None
    };
    let keep_exact = plan.form == Form::Exact && plan.write_glb;
    let mut kept: Vec<[f32; 3]> = Vec::new();
    if keep_exact {
        kept.try_reserve_exact(n * vo)
            .with_context(|| format!("{n} frames of {vo} vertices do not fit in memory"))?;
    }
    let compacting = plan.form == Form::Compact && plan.write_glb;
    let mut frames = EngineFrames::new(engine, source, batch);
    frames.cache_if_small = compacting;
    let mut obj_text = String::new();
    if args.obj_seq.is_some() || plan.needs_rig || keep_exact || !plan.write_glb {
        frames.pass("retargeting", &mut |f, p| {
            if let Some(dir) = &args.obj_seq {
                obj::write_frame(dir, &rest.triangles, p, f, &mut obj_text)?;
            }
            if let Some(s) = solver.as_mut() {
                s.push(f, p)?;
            }
            if keep_exact {
                kept.extend_from_slice(p);
            }
            Ok(())
        })?;
    }
    let compacted = if compacting {
        let shape = Mesh {
            positions: rest.positions.clone(),
            triangles: rest.triangles.clone(),
            ..Mesh::default()
        };
        Some(compact(&mut frames, &shape, args.components.min(n))?)
    } else {
        None
    };
    Ok(Results {
        fit: solver.map(RigSolver::finish),
        compacted,
        kept,
        passes: frames.passes,
        infer_secs: frames.infer_secs,
    })
}

/// The rig fit's and the compact form's errors, in mm.
fn fit_lines(args: &RunArgs, rig: &TargetRig, results: &Results, units: &Units) -> Vec<String> {
    let mut lines = Vec::new();
    if let Some(fit) = &results.fit {
        lines.push(format!(
            "rig fit to {}, weights in [0, 1]{}; residual {}",
            rig.describe(),
            if args.smooth > 0.0 {
                format!(", smoothing {}", args.smooth)
            } else {
                String::new()
            },
            in_mm(&fit.residual, units)
        ));
    }
    if let Some(c) = &results.compacted {
        lines.push(format!(
            "compact: {} principal-component morph targets + the always-on offset, weights in \
             [0, 1]; error {}",
            c.components(),
            in_mm(&c.error, units)
        ));
        lines.push(format!(
            "compact normals: linear normal offsets vs the true normals: p50 {:.2}°, p99 {:.2}°, \
             max {:.1}°",
            c.normal_error.quantile(0.5),
            c.normal_error.quantile(0.99),
            c.normal_error.worst()
        ));
    }
    lines
}

fn animation_name(source: &str) -> String {
    if source.is_empty() {
        "retargeted".to_string()
    } else {
        format!("{source}_retargeted")
    }
}

/// Writes the GLB in its form (B's mesh, or into the avatar); returns a line saying what.
fn write_glb_output(
    rig: &TargetRig,
    form: Form,
    results: &mut Results,
    animation: &GlbAnimation,
    path: &Path,
) -> Result<String> {
    let cannot = || format!("cannot write {}", path.display());
    let weights_animation = |names: Vec<String>, values: Vec<f32>| Animation {
        name: animation.name.to_string(),
        fps: animation.fps,
        data: AnimationData::Weights { names, values },
    };
    match (rig, form) {
        (TargetRig::Avatar(a), _) => {
            let (avatar, face) = (&a.0, &a.1);
            let report = write_avatar(avatar, face, animation, form, results, path)?;
            let driven: Vec<String> = report
                .driven
                .iter()
                .map(|(m, t)| format!("'{m}' ({t} target{})", if *t == 1 { "" } else { "s" }))
                .collect();
            let added = match report.added_targets {
                0 => String::new(),
                k => format!(" ({k} morph targets added to the face)"),
            };
            Ok(format!(
                "into {}: the whole avatar kept; the animation drives {}{added}",
                avatar.path.display(),
                driven.join(", ")
            ))
        }
        (_, Form::Rig) => {
            let fit = results.fit.as_ref().context("the rig fit is missing")?;
            let anim = weights_animation(fit.target_names.clone(), fit.weights.clone());
            write_glb(path, &rig.written_mesh(animation.rest), &[anim]).with_context(cannot)?;
            Ok(format!(
                "rig: {} morph targets, one weight each per frame",
                fit.target_names.len()
            ))
        }
        (_, Form::Compact) => {
            let c = results
                .compacted
                .as_ref()
                .context("the compact form is missing")?;
            let mut mesh = c.mesh(&rig.written_mesh(animation.rest));
            let mut normal_offsets = c.normal_offsets.clone();
            if let Some(s) = rig.placement() {
                for t in &mut mesh.morph_targets {
                    t.deltas.iter_mut().for_each(|d| *d = s.offset(*d));
                }
                for n in normal_offsets.iter_mut().flatten() {
                    *n = s.normal_offset(*n);
                }
            }
            let names = c.targets.iter().map(|t| t.name.clone()).collect();
            let anim = weights_animation(names, c.weights.clone());
            let normals = TargetNormals::Given(&normal_offsets);
            write_glb_with(path, &mesh, &[anim], normals).with_context(cannot)?;
            Ok(format!("compact: {} morph targets", c.targets.len()))
        }
        (_, Form::Exact) => {
            let mut rest = rig.written_mesh(animation.rest);
            rest.morph_targets.clear();
            let mut positions = std::mem::take(&mut results.kept);
            if let Some(s) = rig.placement() {
                positions.iter_mut().for_each(|p| *p = s.apply(*p));
            }
            let anim = Animation {
                name: animation.name.to_string(),
                fps: animation.fps,
                data: AnimationData::Shapes {
                    vertex_count: rest.vertex_count(),
                    positions,
                },
            };
            write_glb(path, &rest, &[anim]).with_context(cannot)?;
            Ok(format!(
                "exact: one morph target per frame ({})",
                animation.frames
            ))
        }
    }
}

/// What the GLB's animation is.
struct GlbAnimation<'a> {
    name: &'a str,
    fps: f32,
    frames: usize,
    rest: &'a Mesh,
}

/// The GLB forms into the avatar.
fn write_avatar(
    avatar: &Avatar,
    face: &FaceMesh,
    animation: &GlbAnimation,
    form: Form,
    results: &Results,
    out: &Path,
) -> Result<faceret::output::into::IntoReport> {
    let (fit, compacted, kept) = (
        results.fit.as_ref(),
        results.compacted.as_ref(),
        &results.kept,
    );
    let exact_targets;
    let exact_normals;
    let exact_weights;
    let into_form = match form {
        Form::Rig => IntoForm::Rig {
            weights: &fit.context("the rig fit is missing")?.weights,
        },
        Form::Compact => {
            let c = compacted.context("the compact form is missing")?;
            IntoForm::Targets {
                targets: &c.targets,
                normal_offsets: &c.normal_offsets,
                weights: &c.weights,
                step: false,
            }
        }
        Form::Exact => {
            let rest = &animation.rest;
            let v = rest.vertex_count();
            let rest_normals = vertex_normals(&rest.positions, &rest.triangles);
            exact_targets = kept
                .chunks_exact(v)
                .enumerate()
                .map(|(f, frame)| MorphTarget {
                    name: format!("frame{f}"),
                    deltas: frame
                        .iter()
                        .zip(&rest.positions)
                        .map(|(p, r)| [p[0] - r[0], p[1] - r[1], p[2] - r[2]])
                        .collect(),
                })
                .collect::<Vec<_>>();
            exact_normals = kept
                .chunks_exact(v)
                .map(|frame| normal_offsets(frame, &rest.triangles, &rest_normals))
                .collect::<Vec<_>>();
            let n = exact_targets.len();
            let mut w = vec![0.0f32; n * n];
            for f in 0..n {
                w[f * n + f] = 1.0;
            }
            exact_weights = w;
            IntoForm::Targets {
                targets: &exact_targets,
                normal_offsets: &exact_normals,
                weights: &exact_weights,
                step: true,
            }
        }
    };
    let anim = IntoAnimation {
        name: animation.name,
        fps: animation.fps,
        frames: animation.frames,
        form: into_form,
    };
    write_into(avatar, face, &anim, out).with_context(|| format!("cannot write {}", out.display()))
}

/// B's rig: `--into`'s face mesh, `--target-rig` (its mesh that is B), or the bundle's target
/// rest mesh.
fn target_rig(args: &RunArgs, target: &faceret::bundle::Character) -> Result<TargetRig> {
    let rest = &target.rest;
    if let Some(path) = &args.into {
        // An FBX avatar is read, and written, as the GLB Blender makes of it.
        let file = faceret::io::gltf_file(path)
            .with_context(|| format!("cannot read the avatar {}", path.display()))?;
        if file != *path {
            crate::emit(&format!(
                "note: {} is read as the GLB Blender makes of it ({})\n",
                path.display(),
                file.display()
            ))?;
        }
        let avatar = Avatar::load(&file)
            .with_context(|| format!("cannot read the avatar {}", path.display()))?;
        let face = avatar.find_face(&rest.positions, args.part.as_deref())?;
        return Ok(TargetRig::Avatar(Box::new((avatar, face))));
    }
    let Some(path) = &args.target_rig else {
        if let Some(part) = &args.part {
            bail!("--part {part}: names B's mesh in --into or --target-rig, and neither is given");
        }
        return Ok(TargetRig::Bundle(rest.clone()));
    };
    let file = faceret::io::load_mesh(path)
        .with_context(|| format!("cannot read the target rig {}", path.display()))?;
    let bundle_file = format!("'{}', {}", target.name, target.rest_path.display());
    let wanted = Wanted {
        what: "target character",
        rest: &rest.positions,
        bundle_file: &bundle_file,
        option: "--part",
    };
    let picked = part::pick(path, file, args.part.as_deref(), &wanted)?;
    let fit =
        match &picked.fit {
            Some(fit) if picked.is_the_character() => fit.clone(),
            other => bail!(
            "{}: the target rig has B's {} vertices but not its shape (a vertex is {:.3}% of the \
             mesh's size away after the best scale, rotation and translation)",
            path.display(),
            picked.mesh.vertex_count(),
            100.0 * other.as_ref().map_or(f64::INFINITY, |f| f.relative_residual())
        ),
        };
    let s = &fit.similarity;
    let in_b_space = picked
        .mesh
        .morph_targets
        .iter()
        .map(|t| MorphTarget {
            name: t.name.clone(),
            deltas: t.deltas.iter().map(|&d| s.offset_back(d)).collect(),
        })
        .collect();
    Ok(TargetRig::File {
        mesh: picked.mesh,
        fit,
        in_b_space,
        note: picked.note,
    })
}

/// `dir/STEM{suffix}` beside `path` (a folder: beside it).
fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "animation".into());
    let dir = path.parent().unwrap_or(Path::new("."));
    dir.join(format!("{stem}{suffix}"))
}

fn strip_parts(mut mesh: Mesh) -> Mesh {
    mesh.parts.clear();
    mesh
}

/// "mean 0.1203 mm, p95 0.3012 mm, p99 0.4100 mm, max 0.9312 mm (frame 41, vertex 812); B's
/// unit: cm (...)".
fn in_mm(stats: &ErrorStats, units: &Units) -> String {
    let mm = units.mm();
    let (worst, f, v) = stats.worst();
    format!(
        "mean {} mm, p95 {} mm, p99 {} mm, max {} mm (frame {f}, vertex {v}); B's unit: {}",
        significant(stats.mean() * mm),
        significant(stats.quantile(0.95) * mm),
        significant(stats.quantile(0.99) * mm),
        significant(f64::from(worst) * mm),
        units.describe()
    )
}

/// Four significant digits, in plain decimals (0.07590, 4.290, 0.00001235).
fn significant(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (3 - x.abs().log10().floor() as i32).clamp(0, 12) as usize;
    format!("{x:.digits$}")
}

fn file_size(path: &Path) -> String {
    match std::fs::metadata(path) {
        Ok(m) if m.len() >= 1 << 20 => format!("{:.1} MB", m.len() as f64 / 1e6),
        Ok(m) => format!("{:.1} kB", m.len() as f64 / 1e3),
        Err(_) => "size unknown".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(significant(0.0759), "0.07590");
        assert_eq!(significant(4.2903), "4.290");
        assert_eq!(significant(0.000012346), "0.00001235");
        assert_eq!(significant(1234.5), "1234");
        assert_eq!(significant(0.0), "0");
    }

    #[test]
    fn default_outputs_sit_next_to_their_files() {
        assert_eq!(
            sibling(Path::new("shots/take1.glb"), "_retargeted.glb"),
            PathBuf::from("shots/take1_retargeted.glb")
        );
        assert_eq!(
            sibling(Path::new("frames"), "_retargeted.glb"),
            PathBuf::from("frames_retargeted.glb")
        );
        assert_eq!(
            sibling(Path::new("me/avatar.glb"), "_animated.glb"),
            PathBuf::from("me/avatar_animated.glb")
        );
    }
}
