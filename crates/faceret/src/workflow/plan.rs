//! The run plan: what a run of a take through a bundle reads and writes, built from
//! [`RunOptions`] and the loaded bundle ([`RunPlan::open`]), and its execution
//! ([`RunPlan::execute`]), which streams the take through the engine and writes the outputs.
//!
//! Building the plan reads the source (the bundle's character picked out of a whole avatar,
//! [`super::source`]), opens B's rig or avatar ([`super::target`]), chooses the form and the
//! output paths ([`Outputs`]) and refuses any output over what the run reads
//! ([`super::guard`]) — all before a frame is retargeted, so every mistake costs nothing. The
//! library prints nothing: what is worth saying on the way, and how far a pass has got, go to
//! the caller's [`RunEvents`]; the execution's lines come back in a [`RunReport`].

use std::path::{Path, PathBuf};

use super::events::RunEvents;
use super::guard::guard_outputs;
use super::options::{Checked, Form, RunOptions};
use super::outputs::{plan_outputs, Outputs};
use super::passes::{retarget, Results, Take};
use super::report::{file_size, fit_lines};
use super::source::{load_source, BundleCharacter, Source, SourceSpec};
use super::target::{TargetRig, TargetSpec};
use super::write::{missing, write_glb_output, GlbAnimation};
use crate::bundle::Character;
use crate::error::{Error, Result};
use crate::mesh::MorphTarget;
use crate::output::units::{character_units, Units};
use crate::output::{curves, exact};
use crate::retarget::{Direction, RetargetOptions, Retargeter};

/// A run, checked and ready: the engine, the take, B's rig, the form and the outputs.
pub struct RunPlan {
    options: RunOptions,
    model: PathBuf,
    engine: Retargeter,
    batch: usize,
    source: Source,
    target: Character,
    units: Units,
    rig: TargetRig,
    rig_targets: Vec<MorphTarget>,
    outputs: Outputs,
}

/// What a run did: its lines for the user (what was retargeted, the fits, each output
/// written) and the numbers behind them.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub lines: Vec<String>,
    pub frames: usize,
    pub fps: f32,
    /// Passes over the take, and the seconds spent in inference over all of them.
    pub passes: usize,
    pub infer_secs: f64,
}

impl RunPlan {
    /// Loads the bundle `model` with the engine `options` ask for, then builds the plan
    /// ([`RunPlan::new`]).
    pub fn open(options: RunOptions, model: &Path, events: &mut dyn RunEvents) -> Result<RunPlan> {
        let engine = open_engine(&options, model)?;
        RunPlan::new(options, model, engine, events)
    }

    /// The plan of `options` on the bundle `model` already loaded in `engine` (in the
    /// direction and with the batch size `options` give): reads the take, opens B's rig,
    /// chooses the form and the outputs and guards them.
    pub fn new(
        options: RunOptions,
        model: &Path,
        engine: Retargeter,
        events: &mut dyn RunEvents,
    ) -> Result<RunPlan> {
        let Checked { batch, units } = options.check()?;
        let source = read_source(&options, &engine, model, events)?;
        let target = engine.target().clone();
        let units = target_units(&engine, units, options.reverse, &target)?;
        let rig = open_target(&options, &target, events)?;
        if let TargetRig::File {
            note: Some(note), ..
        } = &rig
        {
            events.say(&format!("note: --target-rig: {note}\n"))?;
        }
        let rig_targets = rig.targets();
        let outputs = plan_outputs(&options, &rig, &rig_targets)?;
        let (n, vo) = (source.count, engine.target_vertex_count());
        if outputs.form == Form::Exact {
            exact::check_limits(n, vo, source.fps).map_err(|e| exact_limit_error(&options, e))?;
        }
        guard_outputs(&options, model, &engine, &rig, &outputs, n)?;
        Ok(RunPlan {
            options,
            model: model.to_path_buf(),
            engine,
            batch,
            source,
            target,
            units,
            rig,
            rig_targets,
            outputs,
        })
    }

    /// The take, as frames of the bundle's input character.
    pub fn source(&self) -> &Source {
        &self.source
    }

    /// B's rig the take is solved against and written on.
    pub fn rig(&self) -> &TargetRig {
        &self.rig
    }

    /// The form and the paths the run writes.
    pub fn outputs(&self) -> &Outputs {
        &self.outputs
    }

    /// Streams the take through the engine and writes the outputs; returns what was done.
    pub fn execute(mut self, events: &mut dyn RunEvents) -> Result<RunReport> {
        if let Some(dir) = &self.options.obj_seq {
            std::fs::create_dir_all(dir).map_err(|e| {
                Error::invalid(
                    format!("cannot create the folder {}", dir.display()),
                    e.to_string(),
                )
            })?;
        }
        let take = Take {
            engine: &mut self.engine,
            source: &self.source,
            batch: self.batch,
            rest: &self.target.rest,
            rig_targets: &self.rig_targets,
        };
        let mut results = retarget(&self.options, take, &self.outputs, events)?;
        let mut lines = self.run_lines(&results);
        lines.extend(fit_lines(
            self.options.smooth,
            &self.rig,
            &results,
            &self.units,
        ));
        lines.extend(self.write_outputs(&mut results)?);
        Ok(RunReport {
            lines,
            frames: self.source.count,
            fps: self.source.fps,
            passes: results.passes,
            infer_secs: results.infer_secs,
        })
    }

    /// What was retargeted with what, and how fast.
    fn run_lines(&self, results: &Results) -> Vec<String> {
        let (engine, source) = (&self.engine, &self.source);
        let (n, vo) = (source.count, engine.target_vertex_count());
        vec![
            format!(
                "retargeted {n} frames at {} fps ({:.2} s) of {} ({} vertices) onto '{}' ({vo} \
                 vertices) with {}",
                source.fps,
                (n.saturating_sub(1)) as f32 / source.fps,
                self.options.input.display(),
                engine.source_vertex_count(),
                self.target.name,
                self.model.display()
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

    /// Writes the GLB and the curves (the OBJ frames were written while retargeting); returns
    /// a line for each output.
    fn write_outputs(&self, results: &mut Results) -> Result<Vec<String>> {
        let (n, plan, source) = (self.source.count, &self.outputs, &self.source);
        let mut lines = Vec::new();
        if plan.write_glb {
            let animation = GlbAnimation {
                name: &animation_name(&source.name),
                fps: source.fps,
                frames: n,
                rest: &self.target.rest,
            };
            lines.push(write_glb_output(
                &self.rig,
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
        if let Some(csv) = &self.options.curves_out {
            let fit = results.fit.as_ref().ok_or_else(|| missing("the rig fit"))?;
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
        if let Some(dir) = &self.options.obj_seq {
            lines.push(format!("wrote {n} OBJ frames to {}", dir.display()));
        }
        Ok(lines)
    }
}

/// The engine on the bundle `model` as `options` ask (backend, threads, direction, batch).
pub fn open_engine(options: &RunOptions, model: &Path) -> Result<Retargeter> {
    let Checked { batch, .. } = options.check()?;
    let engine_options = RetargetOptions {
        backend: options.backend,
        threads: options.threads(),
        direction: if options.reverse {
            Direction::BToA
        } else {
            Direction::AToB
        },
        max_batch: batch,
    };
    Retargeter::load(model, engine_options)
        .map_err(|e| e.context(format!("cannot load the model bundle {}", model.display())))
}

/// The take, as frames of the bundle's input character (picked out of the file), with its
/// notes and curve bindings said.
fn read_source(
    options: &RunOptions,
    engine: &Retargeter,
    model: &Path,
    events: &mut dyn RunEvents,
) -> Result<Source> {
    let expected = engine.source_vertex_count();
    let character = BundleCharacter::source(engine.source(), options.reverse);
    let source = load_source(&source_spec(options), &character.wanted())?;
    if source.vertex_count != expected {
        return Err(Error::request(format!(
            "{}: {} vertices, but the bundle {} expects {expected}",
            options.input.display(),
            source.vertex_count,
            model.display()
        )));
    }
    announce_source(options, &source, events)?;
    Ok(source)
}

/// Where the take comes from, in `options`.
pub fn source_spec(options: &RunOptions) -> SourceSpec<'_> {
    SourceSpec {
        input: &options.input,
        part: options.source_part.as_deref(),
        fps: options.fps,
        curves: options.curves.as_deref(),
        animation: options.animation.as_deref(),
    }
}

/// Says the source's notes and how its curves bound (with --curves, or when some did not);
/// `--strict` refuses unbound curves.
fn announce_source(
    options: &RunOptions,
    source: &Source,
    events: &mut dyn RunEvents,
) -> Result<()> {
    let mut early: Vec<String> = source.notes.iter().map(|n| format!("note: {n}")).collect();
    if let Some(report) = &source.binding {
        if options.curves.is_some() || !report.unbound.is_empty() {
            early.extend(report.lines());
        }
        if options.strict && !report.unbound.is_empty() {
            events.say(&(early.join("\n") + "\n"))?;
            return Err(Error::request(format!(
                "--strict: {} curve(s) drive no morph target of {}: {}",
                report.unbound.len(),
                options.input.display(),
                report.unbound.join(", ")
            )));
        }
    }
    if early.is_empty() {
        return Ok(());
    }
    events.say(&(early.join("\n") + "\n"))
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
        Error::Invalid { context, message } if context == "bundle manifest" => {
            let manifest = engine.bundle().dir.join(crate::bundle::MANIFEST);
            Error::format(&manifest, message)
        }
        other => other,
    })
}

/// Where B's rig comes from, in `options`.
pub fn target_spec(options: &RunOptions) -> TargetSpec<'_> {
    TargetSpec {
        into: options.into.as_deref(),
        target_rig: options.target_rig.as_deref(),
        part: options.part.as_deref(),
    }
}

/// B's rig (`--into`, `--target-rig`, `--part`), with what was noted on the way said.
fn open_target(
    options: &RunOptions,
    target: &Character,
    events: &mut dyn RunEvents,
) -> Result<TargetRig> {
    let mut notes = Vec::new();
    let rig = TargetRig::open(target, &target_spec(options), &mut notes);
    for note in notes {
        events.say(&format!("note: {note}\n"))?;
    }
    rig
}

/// The exact form's limit counts the frames as sampled: a glTF take is sampled at `--fps` (30
/// by default), not at the rate it was keyed at, which the error must say.
fn exact_limit_error(options: &RunOptions, e: Error) -> Error {
    let sampled = options.curves.is_none()
        && options.fps.is_none()
        && options
            .input
            .extension()
            .and_then(|x| x.to_str())
            .is_some_and(|x| x.eq_ignore_ascii_case("glb") || x.eq_ignore_ascii_case("gltf"));
    if !sampled {
        return e;
    }
    Error::request(format!(
        "{e} ({}: a glTF animation is sampled at {} fps unless --fps gives its own rate; a \
         take keyed at 24 fps has a fifth fewer frames with --fps 24)",
        options.input.display(),
        crate::io::DEFAULT_FPS
    ))
}

fn animation_name(source: &str) -> String {
    if source.is_empty() {
        "retargeted".to_string()
    } else {
        format!("{source}_retargeted")
    }
}
