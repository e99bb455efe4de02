//! The retargeted frames of a run as a [`FrameSource`]: the source take streamed
//! through the engine in batches, replayed for every pass a form needs. A take whose
//! retargeted frames fit in [`CACHE_BYTES`] is kept in memory after the first pass (when the
//! form makes several); a longer one is retargeted again, so memory stays flat for any length.
//! How far a pass has got goes to the caller's [`RunEvents`]: the library draws nothing.

use std::time::Instant;

use super::events::RunEvents;
use super::source::Source;
use crate::error::{Error, Result};
use crate::output::{FrameSource, FrameVisitor};
use crate::retarget::Retargeter;

/// The most retargeted frames kept for later passes, in bytes.
pub const CACHE_BYTES: usize = 256 << 20;

pub struct EngineFrames<'a> {
    pub engine: &'a mut Retargeter,
    pub source: &'a Source,
    pub batch: usize,
    /// Keep the frames after the first pass when they fit in [`CACHE_BYTES`].
    pub cache_if_small: bool,
    cache: Option<Vec<[f32; 3]>>,
    pub passes: usize,
    pub infer_secs: f64,
    events: &'a mut dyn RunEvents,
}

impl<'a> EngineFrames<'a> {
    pub fn new(
        engine: &'a mut Retargeter,
        source: &'a Source,
        batch: usize,
        events: &'a mut dyn RunEvents,
    ) -> Self {
        EngineFrames {
            engine,
            source,
            batch,
            cache_if_small: false,
            cache: None,
            passes: 0,
            infer_secs: 0.0,
            events,
        }
    }
}

impl FrameSource for EngineFrames<'_> {
    fn frame_count(&self) -> usize {
        self.source.count
    }

    fn vertex_count(&self) -> usize {
        self.engine.target_vertex_count()
    }

    fn pass(&mut self, what: &str, visit: &mut FrameVisitor) -> Result<()> {
        let (vi, vo) = (self.engine.source_vertex_count(), self.vertex_count());
        let n = self.source.count;
        if let Some(cache) = &self.cache {
            for (f, frame) in cache.chunks_exact(vo).enumerate() {
                visit(f, frame)?;
            }
            self.passes += 1;
            return Ok(());
        }
        let keep = self.cache_if_small
            && self.passes == 0
            && n.saturating_mul(vo).saturating_mul(12) <= CACHE_BYTES;
        let mut kept = Vec::new();
        if keep {
            kept.reserve_exact(n * vo);
        }
        self.events.pass_started(what, n);
        let chunk = self.batch;
        let mut input = Vec::with_capacity(chunk * vi);
        let mut output = vec![[0.0f32; 3]; chunk * vo];
        let mut frame = Vec::with_capacity(vi);
        let mut weights = Vec::new();
        let mut f = 0;
        while f < n {
            let m = chunk.min(n - f);
            input.clear();
            for i in f..f + m {
                self.source.frames.frame_into(i, &mut weights, &mut frame);
                input.extend_from_slice(&frame);
            }
            let t = Instant::now();
            self.engine
                .retarget_batch_into(&input, m, &mut output[..m * vo])
                .map_err(|e| e.context(format!("retargeting frames {f}..{}", f + m)))?;
            self.infer_secs += t.elapsed().as_secs_f64();
            for j in 0..m {
                let out = &output[j * vo..(j + 1) * vo];
                check_finite(f + j, out)?;
                visit(f + j, out)?;
            }
            if keep {
                kept.extend_from_slice(&output[..m * vo]);
            }
            f += m;
            self.events.pass_progress(f);
        }
        self.events.pass_finished();
        if keep {
            self.cache = Some(kept);
        }
        self.passes += 1;
        Ok(())
    }
}

/// A finite input that the model turns into a non-finite output is the model's failure: say so
/// before anything of it is written.
fn check_finite(frame: usize, positions: &[[f32; 3]]) -> Result<()> {
    match positions
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        None => Ok(()),
        Some(v) => Err(Error::invalid(
            format!("retargeted frame {frame}"),
            format!(
                "the model produced a non-finite position at vertex {v} ({:?}) from a finite \
                 input frame: the take is far outside what the bundle was trained on, or the \
                 bundle is broken; nothing of this frame is written",
                positions[v]
            ),
        )),
    }
}
