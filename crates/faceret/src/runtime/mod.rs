//! Inference backends for a bundle's `model.onnx`.
//!
//! - [`Backend::Auto`] (default): the native backend, else ONNX Runtime when the native one
//!   does not run the graph ([`Error::UnsupportedModel`]).
//! - [`Backend::Ort`]: ONNX Runtime through the `ort` crate, the shared library
//!   loaded at run time (see [`library`] for where it is looked for).
//! - [`Backend::Native`]: faceret's own pure-Rust executor (the crate `faceret-native`, fed a
//!   bundle by [`native`]), which compiles a bundle graph with its tables into fused sparse
//!   products; always built.
//! - [`Backend::Tract`]: the pure-Rust `tract-onnx`, when faceret is built with the cargo
//!   feature `tract`.
//!
//! Each runs one direction of the graph (A→B or B→A): the chosen character's vertices in, the
//! other's out, with the pooling tables fed as inputs (ort: the other direction's vertices as
//! zero frames, docs/bundle.md; native and tract prune that direction away).

pub mod library;
pub mod native;
mod ort_backend;
#[cfg(feature = "tract")]
mod tract_backend;

use std::fmt;
use std::path::Path;

pub use crate::backend::Backend;
use crate::bundle::{Side, TableFeeds};
use crate::error::{Error, Result};

/// The ONNX Runtime library this process loaded, once it has: what a run must not write over.
pub fn loaded_ort_library() -> Option<std::path::PathBuf> {
    ort_backend::loaded_library().map(|(path, _, _)| path)
}

/// What a backend needs to open a graph for one direction.
pub(crate) struct GraphSpec<'a> {
    pub model: &'a Path,
    /// The tables of character a, then b.
    pub feeds: [&'a TableFeeds; 2],
    /// The character whose vertices go in (`a` for `b_from_a`).
    pub input: Side,
    pub threads: usize,
}

impl GraphSpec<'_> {
    pub fn vertices(&self, side: Side) -> usize {
        match side {
            Side::A => self.feeds[0].vertex_count,
            Side::B => self.feeds[1].vertex_count,
        }
    }

    pub fn input_name(&self) -> String {
        format!("{}_vertices", self.input.key())
    }

    pub fn output_name(&self) -> String {
        let (i, o) = (self.input.key(), self.input.other().key());
        format!("{o}_from_{i}")
    }
}

/// One opened graph, one direction.
pub(crate) trait Engine: Send {
    /// `frames` frames of the input character (`frames × V_in × 3` floats) → the output
    /// character's (`frames × V_out × 3`), written into `output`.
    fn run_batch(&mut self, frames: usize, input: &[f32], output: &mut [f32]) -> Result<()>;
    /// One frame through buffers made at load time: the ort backend allocates nothing here.
    fn run_frame(&mut self, input: &[f32], output: &mut [f32]) -> Result<()>;
    /// Backend, library and settings, for logs and benchmarks.
    fn describe(&self) -> String;
}

pub(crate) fn open(backend: Backend, spec: &GraphSpec<'_>) -> Result<Box<dyn Engine>> {
    match backend {
        Backend::Auto => match native::NativeEngine::open(spec) {
            Ok(engine) => Ok(Box::new(engine)),
            Err(refused @ Error::UnsupportedModel { .. }) => {
                let engine = ort_backend::OrtEngine::open(spec).map_err(|e| {
                    e.context(format!("the native backend does not run it ({refused})"))
                })?;
                Ok(Box::new(engine))
            }
            Err(e) => Err(e),
        },
        Backend::Ort => Ok(Box::new(ort_backend::OrtEngine::open(spec)?)),
        Backend::Native => Ok(Box::new(native::NativeEngine::open(spec)?)),
        #[cfg(feature = "tract")]
        Backend::Tract => Ok(Box::new(tract_backend::TractEngine::open(spec)?)),
        #[cfg(not(feature = "tract"))]
        Backend::Tract => Err(Error::BackendUnavailable {
            backend: Backend::Tract,
            reason: "this faceret was built without the pure-Rust backend: rebuild with \
                     `cargo build --release -p faceret-cli --features tract`"
                .into(),
        }),
    }
}

/// A backend's failure on `model`: what it was doing and its own message.
pub(crate) fn backend_error(
    backend: Backend,
    model: &Path,
    what: &str,
    e: impl fmt::Display,
) -> Error {
    Error::Runtime {
        backend,
        model: model.to_path_buf(),
        message: format!("{what}: {e}"),
    }
}
