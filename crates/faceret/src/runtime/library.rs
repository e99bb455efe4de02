//! Finding the ONNX Runtime shared library (`libonnxruntime.so`, `.dylib`, `onnxruntime.dll`).
//!
//! faceret loads ONNX Runtime at run time (the `ort` crate's `load-dynamic`), the library of the
//! PyPI wheel `onnxruntime==1.31.1`. It is looked for, first hit wins:
//!
//! 1. `ORT_DYLIB_PATH` (a file, or a folder holding the library), when set;
//! 2. next to the running program, and in `lib/` beside it;
//! 3. `.faceret/lib/` of the faceret checkout this crate was built in (where
//!    `scripts/setup.sh` puts it), and of the current folder and its parents;
//! 4. the `onnxruntime` Python package of a virtual environment: `$VIRTUAL_ENV`,
//!    `$FACERET_VENV`, the checkout's `.venv`, `.venv` in the current folder and its parents;
//! 5. the `onnxruntime` package of `python3` on the `PATH`.
//!
//! When none is found the error lists every place looked at and says what to run.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The ONNX Runtime release faceret is built and tested against.
pub const ORT_VERSION: &str = "1.31.1";

/// The library's plain file name on this platform: `libonnxruntime.so` on Linux.
pub fn library_file_name() -> String {
    format!(
        "{}onnxruntime{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    )
}

/// Where a library was found, and by which rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    pub path: PathBuf,
    pub how: &'static str,
}

/// Looks for the library as described in the module docs.
pub fn locate() -> Result<Found> {
    locate_uncanonical().map(|f| Found {
        path: std::fs::canonicalize(&f.path).unwrap_or(f.path),
        how: f.how,
    })
}

fn locate_uncanonical() -> Result<Found> {
    let mut looked: Vec<String> = Vec::new();
    if let Some(value) = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()) {
        let p = PathBuf::from(&value);
        if p.is_file() {
            return Ok(Found {
                path: p,
                how: "ORT_DYLIB_PATH",
            });
        }
        if let Some(f) = p.is_dir().then(|| in_dir(&p)).flatten() {
            return Ok(Found {
                path: f,
                how: "ORT_DYLIB_PATH",
            });
        }
        return Err(Error::invalid(
            "ONNX Runtime",
            format!(
                "ORT_DYLIB_PATH is set to {}, which is not the ONNX Runtime library nor a \
                 folder holding it ({}); fix or unset it",
                p.display(),
                library_file_name()
            ),
        ));
    }
    looked.push("ORT_DYLIB_PATH (not set)".into());

    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        for d in [dir.clone(), dir.join("lib")] {
            if let Some(f) = in_dir(&d) {
                return Ok(Found {
                    path: f,
                    how: "next to the program",
                });
            }
            looked.push(d.display().to_string());
        }
    }

    let checkout = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut roots: Vec<PathBuf> = vec![checkout.clone()];
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_path_buf));
    }
    for root in &roots {
        let d = root.join(".faceret/lib");
        if let Some(f) = in_dir(&d) {
            return Ok(Found {
                path: f,
                how: "placed by scripts/setup.sh",
            });
        }
        looked.push(d.display().to_string());
    }

    let mut venvs: Vec<PathBuf> = ["VIRTUAL_ENV", "FACERET_VENV"]
        .iter()
        .filter_map(std::env::var_os)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .collect();
    venvs.extend(roots.iter().map(|r| r.join(".venv")));
    for venv in &venvs {
        if let Some(f) = in_venv(venv) {
            return Ok(Found {
                path: f,
                how: "the onnxruntime Python package",
            });
        }
        looked.push(format!(
            "{}/lib/python3*/site-packages/onnxruntime/capi",
            venv.display()
        ));
    }

    if let Some(f) = from_python() {
        return Ok(Found {
            path: f,
            how: "the onnxruntime Python package of python3",
        });
    }
    looked.push("python3 -c 'import onnxruntime' (no such package)".into());

    Err(Error::invalid(
        "ONNX Runtime",
        format!(
            "the ONNX Runtime library ({name}, version {ORT_VERSION}) was not found. Run \
             `bash scripts/setup.sh` in the faceret checkout (it puts the library in \
             .faceret/lib/), or `pip install onnxruntime=={ORT_VERSION}` into the active Python \
             environment, or set ORT_DYLIB_PATH to the library file (in a wheel: \
             onnxruntime/capi/{name}.{ORT_VERSION}). Looked in: {}",
            looked.join("; "),
            name = library_file_name()
        ),
    ))
}

/// The version string (`1.31.1`) of the ONNX Runtime library at `path`, from its
/// `OrtGetApiBase()->GetVersionString()`; `None` when it is not an ONNX Runtime library.
pub fn library_version(path: &Path) -> Option<String> {
    // SAFETY: loading ONNX Runtime runs no user code beyond its static initialisers, and
    // OrtGetApiBase / GetVersionString take no arguments and return static data.
    unsafe {
        let lib = libloading::Library::new(path).ok()?;
        let get: libloading::Symbol<'_, unsafe extern "C" fn() -> *const ort::sys::OrtApiBase> =
            lib.get(b"OrtGetApiBase").ok()?;
        let base = get();
        if base.is_null() {
            return None;
        }
        let s = ((*base).GetVersionString)();
        if s.is_null() {
            return None;
        }
        std::ffi::CStr::from_ptr(s)
            .to_str()
            .ok()
            .map(str::to_string)
    }
}

/// The library in `dir`: the plain name, else a versioned one (`libonnxruntime.so.1.31.1`,
/// `libonnxruntime.1.31.1.dylib`), the highest version first.
fn in_dir(dir: &Path) -> Option<PathBuf> {
    let plain = dir.join(library_file_name());
    if plain.is_file() {
        return Some(plain);
    }
    let prefix = format!("{}onnxruntime", std::env::consts::DLL_PREFIX);
    let suffix = std::env::consts::DLL_SUFFIX;
    let mut versioned: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                    n.starts_with(&prefix)
                        && n.contains(suffix)
                        && !n.contains("providers")
                        && n[prefix.len()..].starts_with(['.', '-'])
                })
        })
        .collect();
    versioned.sort();
    versioned.pop()
}

fn in_venv(venv: &Path) -> Option<PathBuf> {
    let candidates = [venv.join("lib"), venv.join("lib64"), venv.join("Lib")];
    for lib in candidates {
        let Ok(entries) = std::fs::read_dir(&lib) else {
            continue;
        };
        let mut pythons: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("python") || n == "site-packages")
            })
            .collect();
        pythons.sort();
        for py in pythons.iter().rev() {
            let site = if py.ends_with("site-packages") {
                py.clone()
            } else {
                py.join("site-packages")
            };
            if let Some(f) = in_dir(&site.join("onnxruntime/capi")) {
                return Some(f);
            }
        }
    }
    None
}

fn from_python() -> Option<PathBuf> {
    let out = std::process::Command::new("python3")
        .args([
            "-c",
            "import os, onnxruntime; print(os.path.dirname(onnxruntime.__file__))",
        ])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let dir = String::from_utf8(out.stdout).ok()?;
    in_dir(&Path::new(dir.trim()).join("capi"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versioned_names_are_found_and_providers_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let name = library_file_name();
        std::fs::write(
            dir.path().join(format!(
                "{}onnxruntime_providers_shared{}",
                std::env::consts::DLL_PREFIX,
                std::env::consts::DLL_SUFFIX
            )),
            b"",
        )
        .unwrap();
        assert_eq!(in_dir(dir.path()), None);
        let versioned = if cfg!(target_os = "linux") {
            format!("{name}.{ORT_VERSION}")
        } else {
            name.clone()
        };
        std::fs::write(dir.path().join(&versioned), b"").unwrap();
        assert_eq!(in_dir(dir.path()), Some(dir.path().join(versioned)));
        std::fs::write(dir.path().join(&name), b"").unwrap();
        assert_eq!(in_dir(dir.path()), Some(dir.path().join(name)));
    }

    #[test]
    fn venv_site_packages_are_searched() {
        let venv = tempfile::tempdir().unwrap();
        let capi = venv
            .path()
            .join("lib/python3.11/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        assert_eq!(in_venv(venv.path()), None);
        std::fs::write(capi.join(library_file_name()), b"").unwrap();
        assert_eq!(in_venv(venv.path()), Some(capi.join(library_file_name())));
    }
}
