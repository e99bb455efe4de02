//! The per-frame work of a view: its positions at a time, smooth normals welded across UV
//! seams, and colours (the parts' regions, or the error against the ground truth as a
//! heatmap).

use std::sync::Arc;

use anyhow::anyhow;

use super::{RightKind, Session};
use crate::render::ViewBuffers;
use crate::scene::Topology;
use crate::shading::{
    heat_color, region_color, to_linear, vertex_errors, welded_normals, Rgb, SOURCE_COLOR,
    TARGET_COLOR,
};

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

impl Session {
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
