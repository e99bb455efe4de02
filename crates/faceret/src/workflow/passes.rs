//! The passes of a run over the take: the first writes the OBJ frames, solves the rig and keeps the
//! exact form's frames; the compact form then makes its own.

use super::events::RunEvents;
use super::frames::EngineFrames;
use super::options::{Form, RunOptions};
use super::outputs::Outputs;
use super::source::Source;
use crate::error::{Error, Result};
use crate::mesh::{Mesh, MorphTarget};
use crate::output::compact::{compact, Compact};
use crate::output::rig::{RigFit, RigOptions, RigSolver};
use crate::output::{obj, FrameSource};
use crate::retarget::Retargeter;

/// What the passes over the take produced.
pub struct Results {
    pub fit: Option<RigFit>,
    pub compacted: Option<Compact>,
    /// The exact form's frames.
    pub kept: Vec<[f32; 3]>,
    pub passes: usize,
    pub infer_secs: f64,
}

/// What the passes read: the engine and the take, B's rest mesh and rig targets.
pub struct Take<'a> {
    pub engine: &'a mut Retargeter,
    pub source: &'a Source,
    pub batch: usize,
    pub rest: &'a Mesh,
    pub rig_targets: &'a [MorphTarget],
}

/// Streams the take through the engine: the first pass writes the OBJ frames, solves the rig
/// and keeps the exact form's frames; the compact form then makes its own passes.
pub fn retarget(
    options: &RunOptions,
    take: Take,
    plan: &Outputs,
    events: &mut dyn RunEvents,
) -> Result<Results> {
    let Take {
        engine,
        source,
        batch,
        rest,
        rig_targets,
    } = take;
    let (n, vo) = (source.count, engine.target_vertex_count());
    let mut solver = if plan.needs_rig {
        let options = RigOptions {
            smooth: options.smooth,
        };
        Some(RigSolver::new(&rest.positions, rig_targets, options)?)
    } else {
        None
    };
    let keep_exact = plan.form == Form::Exact && plan.write_glb;
    let mut kept: Vec<[f32; 3]> = Vec::new();
    if keep_exact {
        kept.try_reserve_exact(n * vo).map_err(|e| {
            Error::invalid(
                format!("{n} frames of {vo} vertices do not fit in memory"),
                e.to_string(),
            )
        })?;
    }
    let compacting = plan.form == Form::Compact && plan.write_glb;
    let mut frames = EngineFrames::new(engine, source, batch, events);
    frames.cache_if_small = compacting;
    let mut obj_text = String::new();
    if options.obj_seq.is_some() || plan.needs_rig || keep_exact || !plan.write_glb {
        frames.pass("retargeting", &mut |f, p| {
            if let Some(dir) = &options.obj_seq {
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
        Some(compact(&mut frames, &shape, options.components.min(n))?)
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
