//! The engine behind the right view: a model bundle's [`Retargeter`] mapping each source
//! frame onto the bundle's target character, one frame at a time, with a bounded cache so a
//! looping animation is retargeted once. It runs on ONNX Runtime, or — when that cannot run
//! on this machine (not installed, too old) — on the native backend, saying so.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use faceret::bundle::Bundle;
use faceret::{Backend, RetargetOptions, Retargeter};

use crate::scene::Topology;

/// Most cached output, in bytes.
const CACHE_BYTES: usize = 256 << 20;

pub struct EngineTarget {
    retargeter: Retargeter,
    pub label: String,
    pub topology: Arc<Topology>,
    cache: HashMap<usize, Vec<[f32; 3]>>,
    /// Milliseconds the last engine call took (cache misses only).
    pub last_run_ms: Option<f64>,
    /// Why the default backend could not run, when the engine fell back to the native one.
    pub fallback: Option<faceret::Error>,
}

impl std::fmt::Debug for EngineTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EngineTarget")
            .field("label", &self.label)
            .finish()
    }
}

impl EngineTarget {
    /// Opens the bundle's model (A → B) with the default backend, or with the native one
    /// when the default cannot run here ([`faceret::Error::is_backend_unavailable`]); any
    /// other error (a broken model, one the backend does not run) is returned as it is.
    pub fn open(bundle: Bundle) -> faceret::Result<EngineTarget> {
        let dir = bundle.dir.clone();
        let topology = Topology::of(&bundle.b.rest);
        let name = if bundle.b.name.is_empty() {
            "target".to_string()
        } else {
            bundle.b.name.clone()
        };
        let (retargeter, fallback) =
            match Retargeter::from_bundle(bundle.clone(), RetargetOptions::default()) {
                Ok(r) => (r, None),
                Err(e) if e.is_backend_unavailable() => {
                    let native = RetargetOptions {
                        backend: Backend::Native,
                        ..RetargetOptions::default()
                    };
                    (Retargeter::from_bundle(bundle, native)?, Some(e))
                }
                Err(e) => return Err(e),
            };
        let label = format!("{name} (engine: {})", dir.display());
        Ok(EngineTarget {
            retargeter,
            label,
            topology,
            cache: HashMap::new(),
            last_run_ms: None,
            fallback,
        })
    }

    /// The backend and how it runs, and why it is not the default one when it is not.
    pub fn describe(&self) -> String {
        match &self.fallback {
            None => self.retargeter.describe(),
            Some(why) => format!("{} (instead of: {why})", self.retargeter.describe()),
        }
    }

    /// The error for a source of `got` vertices, which is not the bundle's source character
    /// (said of `context`: the source's label).
    pub fn source_mismatch(&self, context: &str, got: usize) -> faceret::Error {
        faceret::Error::vertex_count(
            context,
            "the source animation",
            got,
            format!(
                "the bundle's source character ({})",
                self.retargeter.source().rest_path.display()
            ),
            self.source_vertex_count(),
        )
    }

    pub fn bundle(&self) -> &Bundle {
        self.retargeter.bundle()
    }

    pub fn source_vertex_count(&self) -> usize {
        self.retargeter.source_vertex_count()
    }

    pub fn target_vertex_count(&self) -> usize {
        self.retargeter.target_vertex_count()
    }

    /// Forgets cached frames (the source animation changed).
    pub fn clear_cache(&mut self) {
        self.cache.clear();
    }

    /// The retargeted positions of source `frame` (given as `source` positions) into `out`.
    pub fn frame(
        &mut self,
        frame: usize,
        source: &[[f32; 3]],
        out: &mut Vec<[f32; 3]>,
    ) -> anyhow::Result<()> {
        if source.len() != self.source_vertex_count() {
            return Err(self.source_mismatch("the engine", source.len()).into());
        }
        if let Some(cached) = self.cache.get(&frame) {
            out.clear();
            out.extend_from_slice(cached);
            return Ok(());
        }
        out.clear();
        out.resize(self.target_vertex_count(), [0.0; 3]);
        let start = Instant::now();
        self.retargeter
            .retarget_frame_into(source, out)
            .map_err(crate::scene::flat)?;
        self.last_run_ms = Some(start.elapsed().as_secs_f64() * 1e3);
        let frame_bytes = out.len() * 12;
        if (self.cache.len() + 1) * frame_bytes <= CACHE_BYTES {
            self.cache.insert(frame, out.clone());
        }
        Ok(())
    }
}
