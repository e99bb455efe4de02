//! [`Retargeter`]: load a model bundle once, then map frames of one character onto the other.
//!
//! ```no_run
//! use faceret::{RetargetOptions, Retargeter};
//!
//! let mut r = Retargeter::load("models/demo", RetargetOptions::default())?;
//! let source = r.source().rest.positions.clone(); // one frame of character A
//! let mut target = vec![[0.0f32; 3]; r.target_vertex_count()];
//! // In a game loop: no allocation per call.
//! r.retarget_frame_into(&source, &mut target)?;
//! # Ok::<(), faceret::Error>(())
//! ```
//!
//! Positions are absolute, in each character's rest-mesh units and vertex order (the bundle's
//! `a_rest.glb` / `b_rest.glb`); standardisation is inside the graph. Every frame's result is
//! independent of the other frames of a batch.

use std::path::Path;

use crate::bundle::{Bundle, Character, Side, TableFeeds};
use crate::error::{Error, Result};
use crate::runtime::{self, Backend, Engine, GraphSpec};

/// Which way to retarget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Direction {
    /// Character A's frames onto B (`b_from_a`): the bundle's source to its target.
    #[default]
    AToB,
    /// Character B's frames onto A (`a_from_b`).
    BToA,
}

impl Direction {
    /// The character whose frames go in.
    pub fn input(self) -> Side {
        match self {
            Direction::AToB => Side::A,
            Direction::BToA => Side::B,
        }
    }
}

/// The most inference threads [`RetargetOptions::threads`] may ask for: past a few per core
/// they only cost, and tens of thousands of threads exhaust the process (a crash, or a pool
/// that never shuts down).
pub const MAX_THREADS: usize = 256;
/// The most frames [`RetargetOptions::max_batch`] may ask for: the backends' buffers grow with
/// the batch (a hundred million frames asked for 388 GB), and past some dozens batching gains
/// nothing.
pub const MAX_BATCH: usize = 1024;

/// How to run a bundle.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RetargetOptions {
    pub backend: Backend,
    /// Threads inside one graph run (ONNX Runtime intra-op threads; tract uses one).
    pub threads: usize,
    pub direction: Direction,
    /// Most frames per graph run in [`Retargeter::retarget_batch`]; longer inputs are split,
    /// which bounds the memory a batch needs.
    pub max_batch: usize,
}

impl Default for RetargetOptions {
    fn default() -> Self {
        RetargetOptions {
            backend: Backend::Auto,
            threads: 1,
            direction: Direction::AToB,
            max_batch: 64,
        }
    }
}

impl RetargetOptions {
    /// Refuses a thread count outside 1..=[`MAX_THREADS`] and a batch outside 1..=[`MAX_BATCH`].
    pub fn check(&self) -> Result<()> {
        let within = |what: &str, value: usize, most: usize| {
            if (1..=most).contains(&value) {
                Ok(())
            } else {
                Err(Error::invalid(
                    "retarget options",
                    format!("{what} is {value}; it must be 1 to {most}"),
                ))
            }
        };
        within("threads", self.threads, MAX_THREADS)?;
        within("max_batch", self.max_batch, MAX_BATCH)
    }
}

/// A loaded bundle with an inference session, ready to retarget frames. `Send`: move it to the
/// thread that uses it. Wrong sizes and non-finite input are errors, never panics.
pub struct Retargeter {
    bundle: Bundle,
    engine: Box<dyn Engine>,
    options: RetargetOptions,
    v_in: usize,
    v_out: usize,
}

impl std::fmt::Debug for Retargeter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Retargeter")
            .field("bundle", &self.bundle.dir)
            .field("options", &self.options)
            .field("engine", &self.engine.describe())
            .finish()
    }
}

impl Retargeter {
    /// Reads and checks the bundle in `bundle_dir` ([`Bundle::load`]), computes both
    /// characters' tables and opens the model with `options.backend`.
    pub fn load(bundle_dir: impl AsRef<Path>, options: RetargetOptions) -> Result<Retargeter> {
        Retargeter::from_bundle(Bundle::load(bundle_dir.as_ref())?, options)
    }

    /// Opens an already loaded bundle.
    pub fn from_bundle(bundle: Bundle, options: RetargetOptions) -> Result<Retargeter> {
        options.check()?;
        let feeds = [
            TableFeeds::new(Side::A, &bundle.a.tables),
            TableFeeds::new(Side::B, &bundle.b.tables),
        ];
        let input = options.direction.input();
        let spec = GraphSpec {
            model: &bundle.model_path,
            feeds: [&feeds[0], &feeds[1]],
            input,
            threads: options.threads,
        };
        let engine = runtime::open(options.backend, &spec)?;
        let v_in = bundle.character(input).vertex_count();
        let v_out = bundle.character(input.other()).vertex_count();
        Ok(Retargeter {
            bundle,
            engine,
            options,
            v_in,
            v_out,
        })
    }

    pub fn bundle(&self) -> &Bundle {
        &self.bundle
    }

    pub fn options(&self) -> &RetargetOptions {
        &self.options
    }

    /// The character whose frames go in (A unless the direction is B→A).
    pub fn source(&self) -> &Character {
        self.bundle.character(self.options.direction.input())
    }

    /// The character whose frames come out.
    pub fn target(&self) -> &Character {
        self.bundle
            .character(self.options.direction.input().other())
    }

    pub fn source_vertex_count(&self) -> usize {
        self.v_in
    }

    pub fn target_vertex_count(&self) -> usize {
        self.v_out
    }

    /// Backend, library, threads and direction, in words.
    pub fn describe(&self) -> String {
        self.engine.describe()
    }

    /// `frame_count` source frames (`frame_count × V_source` positions, frame-major) → as many
    /// target frames (`frame_count × V_target`).
    pub fn retarget_batch(
        &mut self,
        frames: &[[f32; 3]],
        frame_count: usize,
    ) -> Result<Vec<[f32; 3]>> {
        let n = frame_count.checked_mul(self.v_out).ok_or_else(|| {
            Error::invalid(
                "retarget_batch",
                format!("{frame_count} frames is too many"),
            )
        })?;
        let mut out = vec![[0.0f32; 3]; n];
        self.retarget_batch_into(frames, frame_count, &mut out)?;
        Ok(out)
    }

    /// [`Retargeter::retarget_batch`] into the caller's buffer (`frame_count × V_target`).
    /// Runs the graph on at most `options.max_batch` frames at a time.
    pub fn retarget_batch_into(
        &mut self,
        frames: &[[f32; 3]],
        frame_count: usize,
        out: &mut [[f32; 3]],
    ) -> Result<()> {
        self.check_sizes("retarget_batch", frames, frame_count, out)?;
        let step = self.options.max_batch;
        let (vi, vo) = (self.v_in, self.v_out);
        let mut f = 0;
        while f < frame_count {
            let n = step.min(frame_count - f);
            let input = frames[f * vi..(f + n) * vi].as_flattened();
            let output = out[f * vo..(f + n) * vo].as_flattened_mut();
            if n == 1 {
                self.engine.run_frame(input, output)?;
            } else {
                self.engine.run_batch(n, input, output)?;
            }
            f += n;
        }
        Ok(())
    }

    /// One source frame (`V_source` positions) → one target frame written into `out`
    /// (`V_target` positions). Allocates nothing with the ort backend: the graph's input and
    /// output live in buffers bound at load time.
    pub fn retarget_frame_into(&mut self, source: &[[f32; 3]], out: &mut [[f32; 3]]) -> Result<()> {
        self.check_sizes("retarget_frame_into", source, 1, out)?;
        self.engine
            .run_frame(source.as_flattened(), out.as_flattened_mut())
    }

    fn check_sizes(
        &self,
        what: &str,
        frames: &[[f32; 3]],
        frame_count: usize,
        out: &[[f32; 3]],
    ) -> Result<()> {
        // Called per frame: the characters are named only when there is an error.
        let named = |c: &Character| format!("character '{}' ({})", c.name, c.rest_path.display());
        check_frames(what, "source", frames.len(), frame_count, self.v_in, || {
            named(self.source())
        })?;
        check_frames(what, "output", out.len(), frame_count, self.v_out, || {
            named(self.target())
        })?;
        if let Some(i) = frames.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(Error::invalid(
                what,
                format!(
                    "vertex {} of frame {} is not finite: {:?}",
                    i % self.v_in,
                    i / self.v_in,
                    frames[i]
                ),
            ));
        }
        Ok(())
    }
}

/// `positions` are `frame_count` frames of `vertices` each: else a [`Error::VertexCount`]
/// when they are whole frames of another count, an [`Error::Invalid`] when they are not
/// whole frames at all.
fn check_frames(
    call: &str,
    buffer: &str,
    positions: usize,
    frame_count: usize,
    vertices: usize,
    character: impl Fn() -> String,
) -> Result<()> {
    if frame_count.checked_mul(vertices) == Some(positions) {
        return Ok(());
    }
    let plural = if frame_count == 1 { "" } else { "s" };
    if frame_count > 0 && positions % frame_count == 0 {
        let what = if frame_count == 1 {
            format!("the {buffer} frame")
        } else {
            format!("each of the {frame_count} {buffer} frames")
        };
        return Err(Error::vertex_count(
            call,
            what,
            positions / frame_count,
            character(),
            vertices,
        ));
    }
    Err(Error::invalid(
        call,
        format!(
            "{positions} {buffer} positions are not {frame_count} frame{plural} of {vertices} \
             vertices ({})",
            character()
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retargeter_is_send() {
        fn send<T: Send>() {}
        send::<Retargeter>();
    }
}
