//! The passes over the take: the first writes the OBJ frames, solves the rig and keeps the
//! exact form's frames; the compact form then makes its own.

use anyhow::{Context, Result};
use faceret::output::compact::{compact, Compact};
use faceret::output::rig::{RigFit, RigOptions, RigSolver};
use faceret::output::{obj, FrameSource};
use faceret::{Mesh, MorphTarget, Retargeter};

use super::frames::EngineFrames;
use super::outputs::{Form, Plan};
use super::source::Source;
use super::RunArgs;

/// What the passes over the take produced.
pub(super) struct Results {
    pub(super) fit: Option<RigFit>,
    pub(super) compacted: Option<Compact>,
    /// The exact form's frames.
    pub(super) kept: Vec<[f32; 3]>,
    pub(super) passes: usize,
    pub(super) infer_secs: f64,
}

/// Streams the take through the engine: the first pass writes the OBJ frames, solves the rig
/// and keeps the exact form's frames; the compact form then makes its own passes.
pub(super) fn retarget(
    args: &RunArgs,
    engine: &mut Retargeter,
    source: &Source,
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
