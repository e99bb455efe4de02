//! One error type for the whole library: every variant names the file (when there is one)
//! and the problem, so a CLI can show it to a user as it is.
//!
//! The kinds a caller may want to act on have their own variants with typed fields — a
//! vertex count that does not fit ([`Error::VertexCount`]), a backend this build or machine
//! cannot run ([`Error::BackendUnavailable`], [`Error::OrtNotFound`], [`Error::OrtDylibPath`]),
//! a model a backend does not run ([`Error::UnsupportedModel`]), a backend failing
//! ([`Error::Runtime`]) — so that nobody has to match an error's text. The rest
//! ([`Error::Parse`], [`Error::Format`], [`Error::Invalid`], [`Error::Request`]) are problems
//! to show, not to branch on: their message is the point.

use std::path::{Path, PathBuf};

use crate::backend::{Backend, UnknownBackend};

/// Everything that can go wrong in faceret. Never a panic on bad input: an `Error`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be read or written at all.
    #[error("{}: {error}", .path.display())]
    Io {
        path: PathBuf,
        /// Shown in the message (not also as `source()`, which would print it twice in a
        /// chain such as anyhow's `{:#}`).
        error: std::io::Error,
    },
    /// A problem in a text file at a known line (OBJ, CSV).
    #[error("{}:{line}: {message}", .path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A problem in a file that is not tied to one line (glTF, JSON, a folder of frames).
    #[error("{}: {message}", .path.display())]
    Format { path: PathBuf, message: String },
    /// A mesh, animation or landmark set that is well formed as a file but unusable.
    #[error("{context}: {message}")]
    Invalid { context: String, message: String },
    /// A mesh, frame or buffer with another vertex count than the character (or mesh) it
    /// belongs to: `a_rest.glb: the rest mesh has 324 vertices, but character a of
    /// faceret.json has 3311`.
    #[error("{context}: {what} has {got} vertices, but {character} has {expected}")]
    VertexCount {
        /// Where: the file, or the call (`retarget_frame_into`).
        context: String,
        /// What was counted: `the rest mesh`, `the source frame`, `each frame`.
        what: String,
        got: usize,
        /// Whose count it must be: `character 'source' (models/demo/a_rest.glb)`, `the mesh`.
        character: String,
        expected: usize,
    },
    /// A backend name faceret does not know (`--backend`, [`Backend`]'s `FromStr`).
    #[error(transparent)]
    UnknownBackend(#[from] UnknownBackend),
    /// A backend this build of faceret, or this machine, cannot run: tract in a build
    /// without the cargo feature, an ONNX Runtime library that does not load or is too old.
    #[error("backend {backend}: {reason}")]
    BackendUnavailable { backend: Backend, reason: String },
    /// The ONNX Runtime shared library was found nowhere (see `runtime::library`).
    #[error(
        "ONNX Runtime: the ONNX Runtime library ({library}, version {version}) was not found. \
         Run `bash scripts/setup.sh` in the faceret checkout (it puts the library in \
         .faceret/lib/), or `pip install onnxruntime=={version}` into the active Python \
         environment, or set ORT_DYLIB_PATH to the library file (in a wheel: \
         onnxruntime/capi/{library}.{version}). Looked in: {}",
        .looked.join("; ")
    )]
    OrtNotFound {
        /// The library's file name on this platform (`libonnxruntime.so`).
        library: String,
        /// The release faceret is built and tested against.
        version: &'static str,
        /// Every place looked at, in order.
        looked: Vec<String>,
    },
    /// `ORT_DYLIB_PATH` names neither the ONNX Runtime library nor a folder holding it.
    #[error(
        "ONNX Runtime: ORT_DYLIB_PATH is set to {}, which is not the ONNX Runtime library nor \
         a folder holding it ({library}); fix or unset it",
        .path.display()
    )]
    OrtDylibPath { path: PathBuf, library: String },
    /// A model the backend does not run: an operator it does not have (`operator`, with the
    /// `node` using it), or a form of the file or of an operator it does not read.
    #[error("{}: {message}", .model.display())]
    UnsupportedModel {
        backend: Backend,
        model: PathBuf,
        operator: Option<String>,
        node: Option<String>,
        message: String,
    },
    /// The backend failed on a model it had opened (or could not open it for a reason of its
    /// own): the backend's message.
    #[error("{}: {message}", .model.display())]
    Runtime {
        backend: Backend,
        model: PathBuf,
        message: String,
    },
    /// A run asked for what cannot be done as asked — an option out of range, an output over
    /// one of its inputs, a form the target cannot take ([`crate::workflow::plan`]): the
    /// message says which option, as the user gave it.
    #[error("{message}")]
    Request { message: String },
    /// An error with what the caller was doing around it (`retargeting frames 0..64`). The
    /// library never wraps its own errors this way; applications may ([`Error::context`]),
    /// and match [`Error::root`].
    #[error("{context}: {error}")]
    Context { context: String, error: Box<Error> },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn io(path: &Path, error: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            error,
        }
    }

    pub fn parse(path: &Path, line: usize, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }

    pub fn format(path: &Path, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }

    pub fn invalid(context: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            context: context.into(),
            message: message.into(),
        }
    }

    pub fn vertex_count(
        context: impl Into<String>,
        what: impl Into<String>,
        got: usize,
        character: impl Into<String>,
        expected: usize,
    ) -> Self {
        Error::VertexCount {
            context: context.into(),
            what: what.into(),
            got,
            character: character.into(),
            expected,
        }
    }

    pub fn request(message: impl Into<String>) -> Self {
        Error::Request {
            message: message.into(),
        }
    }

    /// This error inside what the caller was doing ([`Error::Context`]).
    pub fn context(self, context: impl Into<String>) -> Self {
        Error::Context {
            context: context.into(),
            error: Box::new(self),
        }
    }

    /// The error under every [`Error::Context`]: what to match on.
    pub fn root(&self) -> &Error {
        let mut e = self;
        while let Error::Context { error, .. } = e {
            e = error;
        }
        e
    }

    /// Whether the backend cannot run at all in this build or on this machine (rather than
    /// failing on a model): another backend may still work.
    pub fn is_backend_unavailable(&self) -> bool {
        matches!(
            self.root(),
            Error::BackendUnavailable { .. }
                | Error::OrtNotFound { .. }
                | Error::OrtDylibPath { .. }
        )
    }

    /// The same error said of `context` (a file, the call that was made) instead of the
    /// context it was made in, for the kinds that carry one ([`Error::Invalid`],
    /// [`Error::VertexCount`]); other kinds name their file already and are kept.
    pub(crate) fn in_context(self, context: impl Into<String>) -> Self {
        match self {
            Error::Invalid { message, .. } => Error::Invalid {
                context: context.into(),
                message,
            },
            Error::VertexCount {
                what,
                got,
                character,
                expected,
                ..
            } => Error::VertexCount {
                context: context.into(),
                what,
                got,
                character,
                expected,
            },
            other => other,
        }
    }
}

/// A copy of the error. `std::io::Error` is not `Clone`: an [`Error::Io`] copy keeps the
/// kind and the message (which is all the message shows), not the OS error value.
impl Clone for Error {
    fn clone(&self) -> Self {
        match self {
            Error::Io { path, error } => Error::Io {
                path: path.clone(),
                error: std::io::Error::new(error.kind(), error.to_string()),
            },
            Error::Parse {
                path,
                line,
                message,
            } => Error::Parse {
                path: path.clone(),
                line: *line,
                message: message.clone(),
            },
            Error::Format { path, message } => Error::Format {
                path: path.clone(),
                message: message.clone(),
            },
            Error::Invalid { context, message } => Error::Invalid {
                context: context.clone(),
                message: message.clone(),
            },
            Error::VertexCount {
                context,
                what,
                got,
                character,
                expected,
            } => Error::VertexCount {
                context: context.clone(),
                what: what.clone(),
                got: *got,
                character: character.clone(),
                expected: *expected,
            },
            Error::UnknownBackend(e) => Error::UnknownBackend(e.clone()),
            Error::BackendUnavailable { backend, reason } => Error::BackendUnavailable {
                backend: *backend,
                reason: reason.clone(),
            },
            Error::OrtNotFound {
                library,
                version,
                looked,
            } => Error::OrtNotFound {
                library: library.clone(),
                version,
                looked: looked.clone(),
            },
            Error::OrtDylibPath { path, library } => Error::OrtDylibPath {
                path: path.clone(),
                library: library.clone(),
            },
            Error::UnsupportedModel {
                backend,
                model,
                operator,
                node,
                message,
            } => Error::UnsupportedModel {
                backend: *backend,
                model: model.clone(),
                operator: operator.clone(),
                node: node.clone(),
                message: message.clone(),
            },
            Error::Runtime {
                backend,
                model,
                message,
            } => Error::Runtime {
                backend: *backend,
                model: model.clone(),
                message: message.clone(),
            },
            Error::Request { message } => Error::Request {
                message: message.clone(),
            },
            Error::Context { context, error } => Error::Context {
                context: context.clone(),
                error: error.clone(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_io_error_is_said_once() {
        let e = Error::io(
            Path::new("x.obj"),
            std::io::Error::new(std::io::ErrorKind::NotFound, "gone"),
        );
        assert_eq!(e.to_string(), "x.obj: gone");
        assert!(std::error::Error::source(&e).is_none());
        assert_eq!(e.clone().to_string(), e.to_string());
    }

    #[test]
    fn context_wraps_and_root_unwraps() {
        let e = Error::vertex_count("take.glb", "each frame", 3, "the mesh", 4);
        assert_eq!(
            e.to_string(),
            "take.glb: each frame has 3 vertices, but the mesh has 4"
        );
        let wrapped = e.context("frames 0..2").context("run");
        assert_eq!(
            wrapped.to_string(),
            "run: frames 0..2: take.glb: each frame has 3 vertices, but the mesh has 4"
        );
        assert!(matches!(
            wrapped.root(),
            Error::VertexCount {
                got: 3,
                expected: 4,
                ..
            }
        ));
        let moved = Error::vertex_count("x", "each frame", 3, "the mesh", 4).in_context("y.glb");
        assert!(moved.to_string().starts_with("y.glb: "), "{moved}");
    }

    #[test]
    fn unavailable_backends_are_told_apart_from_failures() {
        let missing = Error::OrtNotFound {
            library: "libonnxruntime.so".into(),
            version: "1.31.1",
            looked: vec!["/a".into(), "/b".into()],
        };
        assert!(missing.is_backend_unavailable());
        assert!(
            missing.to_string().ends_with("Looked in: /a; /b"),
            "{missing}"
        );
        assert!(missing.context("loading").is_backend_unavailable());
        let failed = Error::Runtime {
            backend: Backend::Native,
            model: "m.onnx".into(),
            message: "the native backend failed: x".into(),
        };
        assert!(!failed.is_backend_unavailable());
        assert_eq!(failed.to_string(), "m.onnx: the native backend failed: x");
    }
}
