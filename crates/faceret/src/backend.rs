//! Which inference backend runs a bundle's graph: the names both the errors ([`crate::error`])
//! and the backends themselves ([`crate::runtime`]) speak of. Only the vocabulary lives here;
//! the backends are in `runtime/`. It imports nothing of the crate: the errors name a
//! [`Backend`], so a name that is none is this module's own [`UnknownBackend`], which
//! `crate::Error` carries.

use std::fmt;
use std::str::FromStr;

/// Which inference engine runs the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Backend {
    /// The fastest for the graph: the native backend, which ran every bundle measured 1.9 to
    /// 47 times faster than ONNX Runtime at batch 1 (anchored and paper graphs, 2k to 9k
    /// vertices; docs/results.md, Engine benchmarks), or ONNX Runtime when the native one does
    /// not run the graph (an operator it does not have).
    #[default]
    Auto,
    /// ONNX Runtime (the shared library of the `onnxruntime` 1.31 Python wheel).
    Ort,
    /// faceret's own executor: the graph compiled with its tables into fused sparse products.
    Native,
    /// tract-onnx, pure Rust (cargo feature `tract`).
    Tract,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Auto => "auto",
            Backend::Ort => "ort",
            Backend::Native => "native",
            Backend::Tract => "tract",
        }
    }

    /// Whether this build of faceret has the backend.
    pub fn is_available(self) -> bool {
        match self {
            Backend::Auto | Backend::Ort | Backend::Native => true,
            Backend::Tract => cfg!(feature = "tract"),
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A backend name faceret does not know (`--backend`, [`Backend`]'s `FromStr`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("backend: unknown backend '{name}' (expected 'auto', 'ort', 'native' or 'tract')")]
pub struct UnknownBackend {
    pub name: String,
}

impl FromStr for Backend {
    type Err = UnknownBackend;
    fn from_str(s: &str) -> Result<Backend, UnknownBackend> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(Backend::Auto),
            "ort" | "onnxruntime" => Ok(Backend::Ort),
            "native" => Ok(Backend::Native),
            "tract" => Ok(Backend::Tract),
            _ => Err(UnknownBackend {
                name: s.to_string(),
            }),
        }
    }
}
