//! Finding the ONNX Runtime shared library (`libonnxruntime.so`, `.dylib`, `onnxruntime.dll`).
//!
//! faceret loads ONNX Runtime at run time (the `ort` crate's `load-dynamic`), the library of the
//! PyPI wheel `onnxruntime==1.31.1`. Where it is looked for is decided when the program runs,
//! never where it was built (no build path is baked into a binary), and never in the current
//! folder or its parents: loading a library runs its code, so a `.faceret/lib` planted in a
//! shared folder must not be picked up ([`crate::locate`] says which folders are trusted).
//! First hit wins:
//!
//! 1. `ORT_DYLIB_PATH` (a file, or a folder holding the library): when set, nothing else is
//!    tried, so a wrong value is an error ([`Error::OrtDylibPath`]), not a silent fallback;
//! 2. next to the running program, and in `lib/` beside it (an installation);
//! 3. `.faceret/lib/` (where `scripts/setup.sh` puts it) of the program's folder and the
//!    folders above it: `target/release/faceret` of a checkout, run from anywhere (tests and CI
//!    that put `CARGO_TARGET_DIR` outside the checkout set `ORT_DYLIB_PATH`, as
//!    `scripts/test.sh` does);
//! 4. the `onnxruntime` Python package of a virtual environment: `$VIRTUAL_ENV`,
//!    `$FACERET_VENV`, then `.venv` of the program's folder and the folders above it;
//! 5. the `onnxruntime` package of `python3` on the `PATH` (run in the filesystem's root, so
//!    that no module of the current folder is imported).
//!
//! When none is found the error ([`Error::OrtNotFound`]) lists every place looked at and says
//! what to run.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::locate::Places;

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

/// What the search reads from the environment, so that tests can give their own.
#[derive(Debug, Clone, Default)]
pub struct SearchEnv {
    /// `ORT_DYLIB_PATH`.
    pub dylib_path: Option<PathBuf>,
    /// `$VIRTUAL_ENV`, `$FACERET_VENV` (those set).
    pub venvs: Vec<PathBuf>,
    /// Whether to ask `python3` on the `PATH` last.
    pub ask_python: bool,
}

impl SearchEnv {
    /// This process's environment.
    pub fn here() -> SearchEnv {
        SearchEnv {
            dylib_path: crate::locate::env_path("ORT_DYLIB_PATH"),
            venvs: ["VIRTUAL_ENV", "FACERET_VENV"]
                .iter()
                .filter_map(|v| crate::locate::env_path(v))
                .collect(),
            ask_python: true,
        }
    }
}

/// Looks for the library as described in the module docs.
pub fn locate() -> Result<Found> {
    locate_in(&Places::here(), &SearchEnv::here()).map(|f| Found {
        path: std::fs::canonicalize(&f.path).unwrap_or(f.path),
        how: f.how,
    })
}

/// [`locate`] from `places` with `env`.
pub fn locate_in(places: &Places, env: &SearchEnv) -> Result<Found> {
    let found = |path: PathBuf, how: &'static str| Ok(Found { path, how });
    if let Some(p) = &env.dylib_path {
        if p.is_file() {
            return found(p.clone(), "ORT_DYLIB_PATH");
        }
        if let Some(f) = p.is_dir().then(|| in_dir(p)).flatten() {
            return found(f, "ORT_DYLIB_PATH");
        }
        return Err(Error::OrtDylibPath {
            path: p.clone(),
            library: library_file_name(),
        });
    }
    let mut looked: Vec<String> = vec!["ORT_DYLIB_PATH (not set)".into()];

    if let Some(dir) = &places.program_dir {
        for d in [dir.clone(), dir.join("lib")] {
            if let Some(f) = in_dir(&d) {
                return found(f, "next to the program");
            }
            looked.push(d.display().to_string());
        }
    }

    for d in places.candidates(".faceret/lib", None) {
        if let Some(f) = in_dir(&d) {
            return found(f, "placed by scripts/setup.sh");
        }
        looked.push(d.display().to_string());
    }

    let mut venvs = env.venvs.clone();
    venvs.extend(places.candidates(".venv", None));
    for venv in &venvs {
        if let Some(f) = in_venv(venv) {
            return found(f, "the onnxruntime Python package");
        }
        looked.push(format!(
            "{}/lib/python3*/site-packages/onnxruntime/capi",
            venv.display()
        ));
    }

    if env.ask_python {
        if let Some(f) = from_python() {
            return found(f, "the onnxruntime Python package of python3");
        }
        looked.push("python3 -c 'import onnxruntime' (no such package)".into());
    }

    Err(Error::OrtNotFound {
        library: library_file_name(),
        version: ORT_VERSION,
        looked,
    })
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
        // `python3 -c` imports from its current folder first: not from the user's
        .current_dir(Path::new("/"))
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

    /// A fake library file at `dir` (the search only looks at names).
    fn fake_library(dir: &Path) -> PathBuf {
        std::fs::create_dir_all(dir).unwrap();
        let p = dir.join(library_file_name());
        std::fs::write(&p, b"").unwrap();
        p
    }

    fn quiet() -> SearchEnv {
        SearchEnv {
            ask_python: false,
            ..SearchEnv::default()
        }
    }

    #[test]
    fn a_checkouts_library_is_found_from_its_program_never_from_the_current_folder() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        let lib = fake_library(&root.join("checkout/.faceret/lib"));
        // `checkout/target/release/faceret`, wherever it is run from.
        let release = root.join("checkout/target/release");
        std::fs::create_dir_all(&release).unwrap();
        let program = Places {
            program_dir: Some(release.clone()),
        };
        let f = locate_in(&program, &quiet()).unwrap();
        assert_eq!((f.path, f.how), (lib.clone(), "placed by scripts/setup.sh"));
        // Beside the program comes first.
        let beside = fake_library(&release.join("lib"));
        assert_eq!(locate_in(&program, &quiet()).unwrap().path, beside);
        // A program elsewhere does not find the checkout's (the current folder is no place).
        let elsewhere = Places {
            program_dir: Some(root.join("cache/target/debug/deps")),
        };
        assert!(locate_in(&elsewhere, &quiet()).is_err());
    }

    #[test]
    fn ort_dylib_path_is_the_only_place_when_set() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        let lib = fake_library(&root.join("checkout/.faceret/lib"));
        let places = Places { program_dir: None };
        let mut env = quiet();
        env.dylib_path = Some(root.join("checkout/.faceret/lib"));
        assert_eq!(locate_in(&places, &env).unwrap().path, lib);
        env.dylib_path = Some(root.join("nowhere"));
        match locate_in(&places, &env) {
            Err(Error::OrtDylibPath { path, .. }) => assert_eq!(path, root.join("nowhere")),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn not_found_lists_every_place_in_order() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        std::fs::create_dir_all(root.join("bin")).unwrap();
        let places = Places {
            program_dir: Some(root.join("bin")),
        };
        let mut env = quiet();
        env.venvs = vec![root.join("venv")];
        let Err(Error::OrtNotFound { looked, .. }) = locate_in(&places, &env) else {
            panic!("found a library in an empty folder");
        };
        let at = |s: &str| looked.iter().position(|l| l.starts_with(s)).unwrap();
        let (bin, bin_lib, root_lib, venv, bin_venv) = (
            at(&root.join("bin").display().to_string()),
            at(&root.join("bin/.faceret/lib").display().to_string()),
            at(&root.join(".faceret/lib").display().to_string()),
            at(&root.join("venv/lib/python3*").display().to_string()),
            at(&root.join("bin/.venv/lib").display().to_string()),
        );
        assert!(bin < bin_lib && bin_lib < root_lib && root_lib < venv && venv < bin_venv);
        assert_eq!(looked[0], "ORT_DYLIB_PATH (not set)");
    }
}
