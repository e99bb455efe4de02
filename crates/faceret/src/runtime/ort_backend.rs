//! The ONNX Runtime backend.
//!
//! The library is loaded once per process (see [`super::library`]). Each engine holds one
//! session and every table input as an ONNX Runtime tensor made at load time. Per-frame runs go
//! through an [`IoBinding`] whose input and output tensors are allocated at load time too: a
//! frame is copied into the bound input, `RunWithBinding` runs, the bound output is copied out,
//! and nothing is allocated on the Rust side. Batches borrow the caller's frames as the input
//! tensor (no copy) and copy the output out.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;
use ort::memory::Allocator;
use ort::session::{IoBinding, Session, SessionInputValue};
use ort::value::{DynValue, Tensor, TensorRef};
use ort::AsPointer;

use super::{backend_error, library, Backend, Engine, GraphSpec};
use crate::bundle::input_names;
use crate::error::{Error, Result};

struct Runtime {
    env: Environment,
    library: PathBuf,
    how: &'static str,
    version: String,
}

static RUNTIME: OnceLock<Result<Runtime>> = OnceLock::new();

/// Loads ONNX Runtime once per process; later calls return the same library (or a copy of
/// the same error).
fn runtime() -> Result<&'static Runtime> {
    RUNTIME
        .get_or_init(load_runtime)
        .as_ref()
        .map_err(Error::clone)
}

fn load_runtime() -> Result<Runtime> {
    let found = library::locate()?;
    let unusable = |reason: String| Error::BackendUnavailable {
        backend: Backend::Ort,
        reason,
    };
    let version = library::library_version(&found.path).ok_or_else(|| {
        unusable(format!(
            "{} ({}) is not an ONNX Runtime library (no OrtGetApiBase); faceret needs ONNX \
             Runtime {} (run `bash scripts/setup.sh`, or set ORT_DYLIB_PATH)",
            found.path.display(),
            found.how,
            library::ORT_VERSION
        ))
    })?;
    let minor = version
        .split('.')
        .nth(1)
        .and_then(|m| m.parse::<u32>().ok());
    if version.split('.').next() != Some("1") || minor < Some(ort::MINOR_VERSION) {
        return Err(unusable(format!(
            "{} ({}) is version {version}; faceret needs 1.{} or newer ({} is the tested \
             one: run `bash scripts/setup.sh`, or set ORT_DYLIB_PATH)",
            found.path.display(),
            found.how,
            ort::MINOR_VERSION,
            library::ORT_VERSION
        )));
    }
    let builder = ort::init_from(&found.path).map_err(|e| {
        unusable(format!(
            "cannot load {} ({}): {e}. faceret needs ONNX Runtime {} (run `bash \
             scripts/setup.sh`, or set ORT_DYLIB_PATH)",
            found.path.display(),
            found.how,
            library::ORT_VERSION
        ))
    })?;
    let env = builder
        .with_name("faceret")
        .build()
        .map_err(|e| unusable(format!("cannot start it ({}): {e}", found.path.display())))?;
    Ok(Runtime {
        env,
        version,
        library: found.path,
        how: found.how,
    })
}

/// The library the process loaded, how it was found and its version, once loaded.
pub fn loaded_library() -> Option<(PathBuf, &'static str, String)> {
    match RUNTIME.get() {
        Some(Ok(r)) => Some((r.library.clone(), r.how, r.version.clone())),
        _ => None,
    }
}

pub(crate) struct OrtEngine {
    session: Session,
    model: PathBuf,
    /// Every input but the one carrying frames, as tensors made at load time.
    fixed: Vec<(String, DynValue)>,
    input_name: String,
    output_name: String,
    v_in: usize,
    v_out: usize,
    threads: usize,
    /// The per-frame binding and the tensors bound to it (shape [1, V, 3]).
    binding: IoBinding,
    frame_in: Tensor<f32>,
    frame_out: Tensor<f32>,
}

fn ort_err<'a>(model: &'a Path, what: &str) -> impl Fn(ort::Error) -> Error + 'a {
    let what = what.to_string();
    move |e| backend_error(Backend::Ort, model, &what, e)
}

impl OrtEngine {
    pub fn open(spec: &GraphSpec<'_>) -> Result<OrtEngine> {
        let rt = runtime()?;
        let model = spec.model;
        let threads = spec.threads.max(1);
        let builder = Session::builder(&rt.env)
            .map_err(ort_err(model, "cannot create an ONNX Runtime session"))?;
        let configure = |e: ort::Error<_>| {
            backend_error(Backend::Ort, model, "cannot configure the session", e)
        };
        let builder = builder.with_intra_threads(threads).map_err(configure)?;
        let builder = builder.with_inter_threads(1).map_err(configure)?;
        let mut builder = builder.with_intra_op_spinning(false).map_err(configure)?;
        let session = builder
            .commit_from_file(model)
            .map_err(ort_err(model, "ONNX Runtime cannot load the model"))?;
        check_interface(&session, model)?;

        let input_name = spec.input_name();
        let output_name = spec.output_name();
        let other = spec.input.other();
        let v_in = spec.vertices(spec.input);
        let v_out = spec.vertices(other);

        let mut fixed: Vec<(String, DynValue)> = Vec::new();
        for feeds in spec.feeds {
            for (name, shape, data) in feeds.int_inputs() {
                let t = Tensor::from_array((shape, data.to_vec()))
                    .map_err(ort_err(model, "cannot make a table tensor"))?;
                fixed.push((name, t.into_dyn()));
            }
            for (name, shape, data) in feeds.float_inputs() {
                let t = Tensor::from_array((shape, data.to_vec()))
                    .map_err(ort_err(model, "cannot make a table tensor"))?;
                fixed.push((name, t.into_dyn()));
            }
        }
        // The other direction runs on zero frames.
        let empty = Tensor::<f32>::from_array(([0usize, spec.vertices(other), 3], Vec::new()))
            .map_err(ort_err(model, "cannot make an empty input"))?;
        fixed.push((format!("{}_vertices", other.key()), empty.into_dyn()));

        let allocator = Allocator::default();
        let mut frame_in = Tensor::<f32>::new(&allocator, [1usize, v_in, 3])
            .map_err(ort_err(model, "cannot allocate the frame input"))?;
        frame_in.extract_tensor_mut().1.fill(0.0);
        let mut frame_out = Tensor::<f32>::new(&allocator, [1usize, v_out, 3])
            .map_err(ort_err(model, "cannot allocate the frame output"))?;
        let mut binding = session
            .create_binding()
            .map_err(ort_err(model, "cannot create an I/O binding"))?;
        for (name, value) in &fixed {
            binding
                .bind_input(name.as_str(), value)
                .map_err(ort_err(model, "cannot bind a table"))?;
        }
        binding
            .bind_input(input_name.as_str(), &frame_in)
            .map_err(ort_err(model, "cannot bind the frame input"))?;
        binding
            .bind_output(output_name.as_str(), &mut frame_out)
            .map_err(ort_err(model, "cannot bind the frame output"))?;
        Ok(OrtEngine {
            session,
            model: model.to_path_buf(),
            fixed,
            input_name,
            output_name,
            v_in,
            v_out,
            threads,
            binding,
            frame_in,
            frame_out,
        })
    }
}

/// The model must have every input and both outputs of docs/bundle.md.
fn check_interface(session: &Session, model: &Path) -> Result<()> {
    let have: Vec<&str> = session.inputs().iter().map(|i| i.name()).collect();
    for name in input_names() {
        if !have.contains(&name.as_str()) {
            return Err(Error::format(
                model,
                format!(
                    "the graph has no input '{name}' (docs/bundle.md); its inputs are {}",
                    have.join(", ")
                ),
            ));
        }
    }
    if let Some(extra) = have.iter().find(|n| !input_names().iter().any(|x| x == *n)) {
        return Err(Error::format(
            model,
            format!("the graph has an input '{extra}' that docs/bundle.md does not define"),
        ));
    }
    let outs: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
    for name in ["b_from_a", "a_from_b"] {
        if !outs.contains(&name) {
            return Err(Error::format(
                model,
                format!(
                    "the graph has no output '{name}' (docs/bundle.md); its outputs are {}",
                    outs.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

impl Engine for OrtEngine {
    fn run_batch(&mut self, frames: usize, input: &[f32], output: &mut [f32]) -> Result<()> {
        debug_assert_eq!(input.len(), frames * self.v_in * 3);
        debug_assert_eq!(output.len(), frames * self.v_out * 3);
        let model = self.model.clone();
        let x = TensorRef::from_array_view(([frames, self.v_in, 3], input))
            .map_err(ort_err(&model, "cannot wrap the input frames"))?;
        let mut feed: Vec<(&str, SessionInputValue<'_>)> = Vec::with_capacity(self.fixed.len() + 1);
        for (name, value) in &self.fixed {
            feed.push((name.as_str(), value.into()));
        }
        feed.push((self.input_name.as_str(), x.into()));
        let outputs = self
            .session
            .run(feed)
            .map_err(ort_err(&model, "ONNX Runtime failed to run the model"))?;
        let value = outputs.get(self.output_name.as_str()).ok_or_else(|| {
            backend_error(
                Backend::Ort,
                &model,
                "the run gave no output",
                &self.output_name,
            )
        })?;
        let (shape, data) = value
            .try_extract_tensor::<f32>()
            .map_err(ort_err(&model, "the output is not an f32 tensor"))?;
        if data.len() != output.len() {
            return Err(backend_error(
                Backend::Ort,
                &model,
                &format!("'{}' has the wrong shape", self.output_name),
                format!("{shape:?}, expected [{frames}, {}, 3]", self.v_out),
            ));
        }
        output.copy_from_slice(data);
        Ok(())
    }

    fn run_frame(&mut self, input: &[f32], output: &mut [f32]) -> Result<()> {
        debug_assert_eq!(input.len(), self.v_in * 3);
        debug_assert_eq!(output.len(), self.v_out * 3);
        self.frame_in.extract_tensor_mut().1.copy_from_slice(input);
        // SAFETY: the session and binding are alive and owned by `self`; RunWithBinding is the
        // C API call `Session::run_binding` makes, minus the output wrappers it allocates.
        let status = unsafe {
            (ort::api().RunWithBinding)(
                self.session.ptr().cast_mut(),
                std::ptr::null(),
                self.binding.ptr(),
            )
        };
        // SAFETY: `status` was just returned by the ONNX Runtime API.
        unsafe { ort::Error::result_from_status(status) }.map_err(|e| {
            backend_error(
                Backend::Ort,
                &self.model,
                "ONNX Runtime failed to run the model",
                e,
            )
        })?;
        output.copy_from_slice(self.frame_out.extract_tensor().1);
        Ok(())
    }

    fn describe(&self) -> String {
        let lib = loaded_library()
            .map(|(p, how, v)| format!("ONNX Runtime {v} from {} ({how})", p.display()))
            .unwrap_or_else(|| "ONNX Runtime".into());
        format!(
            "ort backend, {lib}, {} intra-op thread{}, {} → {}",
            self.threads,
            if self.threads == 1 { "" } else { "s" },
            self.input_name,
            self.output_name
        )
    }
}
