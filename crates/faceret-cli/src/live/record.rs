//! `--record OUT.glb` and `--curves-out OUT.csv`: the session's B rig weights, kept frame by
//! frame and written when it stops — the GLB as `faceret run`'s rig form (B's mesh with its
//! morph targets and a weights animation), the CSV as `run --curves-out` writes it. Frames
//! are kept in the order they were retargeted, one after the other at the stream's rate (a
//! dropped or lost frame closes its gap, as the CSV reader does with tracking losses). At most
//! [`MAX_FRAMES`] frames are kept, so memory stays bounded on any session; past that the
//! recording stops and says so.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use faceret::io::gltf_write::write_glb;
use faceret::output::curves;
use faceret::{Animation, AnimationData, Mesh};

use super::input::Frame;

/// One hour at 60 frames a second.
pub const MAX_FRAMES: usize = 60 * 60 * 60;
/// Intervals looked at for the rate of a stream without one of its own.
const RATE_SAMPLES: usize = 256;

pub struct Recording {
    names: Vec<String>,
    weights: Vec<f32>,
    frames: usize,
    /// The stream's own rate (a Live Link Face frame time's).
    rate: Option<f64>,
    intervals: Vec<f64>,
    last_arrival: Option<Instant>,
    pub full: bool,
}

impl Recording {
    pub fn new(names: &[String]) -> Recording {
        Recording {
            names: names.to_vec(),
            weights: Vec::new(),
            frames: 0,
            rate: None,
            intervals: Vec::with_capacity(RATE_SAMPLES),
            last_arrival: None,
            full: false,
        }
    }

    /// Keeps one frame of B's `weights` (past [`MAX_FRAMES`]: nothing, and `full` is set).
    pub fn push(&mut self, weights: &[f32], frame: &Frame, arrived: Instant) {
        if self.frames >= MAX_FRAMES {
            self.full = true;
            return;
        }
        if self.rate.is_none() {
            self.rate = frame.time.and_then(|t| t.rate());
        }
        if let Some(last) = self.last_arrival {
            if self.intervals.len() < RATE_SAMPLES {
                self.intervals
                    .push(arrived.duration_since(last).as_secs_f64());
            }
        }
        self.last_arrival = Some(arrived);
        self.weights.extend_from_slice(weights);
        self.frames += 1;
    }

    #[cfg(test)]
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The recording's frame rate: the stream's own, else the median time between frames
    /// that arrived (rounded), else 60.
    pub fn fps(&self) -> f32 {
        if let Some(r) = self.rate {
            return r as f32;
        }
        let mut dts: Vec<f64> = self
            .intervals
            .iter()
            .copied()
            .filter(|&d| d > 1e-4)
            .collect();
        if dts.is_empty() {
            return 60.0;
        }
        dts.sort_by(f64::total_cmp);
        (1.0 / dts[dts.len() / 2]).round().clamp(1.0, 1000.0) as f32
    }

    /// Writes the GLB on B's `mesh` and the CSV; lines saying what was written.
    pub fn write(
        &self,
        glb: Option<&Path>,
        csv: Option<&Path>,
        mesh: &Mesh,
        name: &str,
    ) -> Result<Vec<String>> {
        let mut lines = Vec::new();
        if self.frames == 0 {
            for path in glb.into_iter().chain(csv) {
                lines.push(format!(
                    "not written: {} (no frame was retargeted)",
                    path.display()
                ));
            }
            return Ok(lines);
        }
        let fps = self.fps();
        let seconds = (self.frames - 1) as f32 / fps;
        if let Some(path) = glb {
            let mut mesh = mesh.clone();
            mesh.parts.clear();
            let animation = Animation {
                name: name.to_string(),
                fps,
                data: AnimationData::Weights {
                    names: self.names.clone(),
                    values: self.weights.clone(),
                },
            };
            write_glb(path, &mesh, &[animation])
                .with_context(|| format!("cannot write {}", path.display()))?;
            lines.push(format!(
                "wrote {} ({} frames at {fps} fps, {seconds:.2} s; {} morph targets)",
                path.display(),
                self.frames,
                self.names.len()
            ));
        }
        if let Some(path) = csv {
            curves::write_livelink_csv(path, &self.names, &self.weights, fps)?;
            lines.push(format!(
                "wrote {} ({} frames at {fps} fps)",
                path.display(),
                self.frames
            ));
        }
        if self.full {
            lines.push(format!(
                "note: the recording holds the first {MAX_FRAMES} frames only (an hour at 60 fps)"
            ));
        }
        Ok(lines)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faceret::io::livelink_udp::FrameTime;

    fn frame(time: Option<FrameTime>) -> Frame {
        Frame {
            curves: [0.0; 61],
            seconds: None,
            time,
        }
    }

    #[test]
    fn the_rate_is_the_streams_else_measured() {
        let mut r = Recording::new(&["a".to_string()]);
        assert_eq!(r.fps(), 60.0);
        let t0 = Instant::now();
        for i in 0..10u32 {
            r.push(
                &[0.5],
                &frame(None),
                t0 + std::time::Duration::from_millis(40 * u64::from(i)),
            );
        }
        assert_eq!((r.frames(), r.fps()), (10, 25.0));
        r.push(&[0.5], &frame(Some(FrameTime::at(3, 30.0))), Instant::now());
        assert_eq!(r.fps(), 30.0);
    }
}
