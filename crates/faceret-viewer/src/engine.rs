//! The engine behind the right view: a model bundle's [`Retargeter`] mapping each source
//! frame onto the bundle's target character, one frame at a time, with a bounded cache so a
//! looping animation is retargeted once. It runs on the default backend (`auto`: the native
//! one, so ONNX Runtime need not be installed; ONNX Runtime only for a graph the native one
//! does not run).

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use faceret::bundle::Bundle;
use faceret::{RetargetOptions, Retargeter};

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
}

impl std::fmt::Debug for EngineTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EngineTarget")
            .field("label", &self.label)
            .finish()
    }
}

impl EngineTarget {
    /// Opens the bundle's model (A → B) with the default backend ([`faceret::Backend::Auto`]).
    pub fn open(bundle: Bundle) -> faceret::Result<EngineTarget> {
        let dir = bundle.dir.clone();
        let topology = Topology::of(&bundle.b.rest);
        let name = if bundle.b.name.is_empty() {
            "target".to_string()
        } else {
            bundle.b.name.clone()
        };
        let retargeter = Retargeter::from_bundle(bundle, RetargetOptions::default())?;
        let label = format!("{name} (engine: {})", dir.display());
        Ok(EngineTarget {
            retargeter,
            label,
            topology,
            cache: HashMap::new(),
            last_run_ms: None,
        })
    }

    /// The backend and how it runs.
    pub fn describe(&self) -> String {
        self.retargeter.describe()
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
