//! Finding, at run time, what the CLI uses from a faceret checkout — the demo bundle
//! (`models/demo`, the default of `faceret run`) and `faceret bench`'s companion script
//! (`tests/engine_bench.py`) — instead of baking the path of the checkout the program was
//! built in (which is wrong for a copied or installed program and for every other checkout).
//!
//! Each is looked for, first hit wins: an environment variable naming it (`FACERET_MODELS`,
//! `FACERET_ENGINE_BENCH`: when set, nothing else is tried, so a wrong value is an error, not a
//! silent fallback); then the program's folder and the folders above it
//! (`target/release/faceret` of a checkout finds `../../models/demo`; a copy of the program with
//! `models/` or the script beside it works too) — the search of [`faceret::locate`], which finds
//! the ONNX Runtime library the same way. Never the current folder or its parents: the script
//! is run and the bundle used without being named, so a planted one must not be picked up. The
//! errors say where they looked and what to pass instead.

use std::path::{Path, PathBuf};

use faceret::locate::{env_path, Places};

/// The folder holding the bundles (`$FACERET_MODELS/demo` is the default bundle).
pub const MODELS_ENV: &str = "FACERET_MODELS";
/// `faceret bench`'s Python script.
pub const ENGINE_BENCH_ENV: &str = "FACERET_ENGINE_BENCH";

/// The demo bundle, relative to a checkout.
const DEMO: &str = "models/demo";
/// The benchmark script, relative to a checkout, and its name beside the program.
const ENGINE_BENCH: &str = "tests/engine_bench.py";
const ENGINE_BENCH_BESIDE: &str = "engine_bench.py";

/// The bundle `faceret run` uses without `--model`: `$FACERET_MODELS/demo`, else `models/demo`
/// found as the module docs say.
pub fn demo_bundle() -> anyhow::Result<PathBuf> {
    demo_bundle_in(&Places::here(), env_path(MODELS_ENV))
}

/// [`demo_bundle`] from `places`, with `models` the value of `FACERET_MODELS`.
pub fn demo_bundle_in(places: &Places, models: Option<PathBuf>) -> anyhow::Result<PathBuf> {
    let is_bundle = |dir: &Path| dir.join(faceret::bundle::MANIFEST).is_file();
    if let Some(models) = models {
        let demo = models.join("demo");
        if is_bundle(&demo) {
            return Ok(demo);
        }
        anyhow::bail!(
            "no --model given and {MODELS_ENV}={} holds no demo bundle ({} is missing); pass \
             --model DIR (a bundle folder with {}), or point {MODELS_ENV} at the folder that \
             holds demo/",
            models.display(),
            demo.join(faceret::bundle::MANIFEST).display(),
            faceret::bundle::MANIFEST
        );
    }
    if let Some(found) = places
        .candidates(DEMO, None)
        .into_iter()
        .find(|d| is_bundle(d))
    {
        return Ok(found);
    }
    anyhow::bail!(
        "no --model given and no demo bundle found ({}); pass --model DIR (a bundle folder with \
         {}), set {MODELS_ENV} to the folder that holds demo/, or train one with \
         `faceret-train fit ... --out models/NAME`",
        places.described(&format!("{DEMO}/{}", faceret::bundle::MANIFEST)),
        faceret::bundle::MANIFEST
    )
}

/// `faceret bench`'s Python script: `$FACERET_ENGINE_BENCH`, else `engine_bench.py` beside
/// the program or `tests/engine_bench.py` found as the module docs say. The error is one line
/// for the report (the Python comparison is optional).
pub fn engine_bench_script() -> Result<PathBuf, String> {
    engine_bench_script_in(&Places::here(), env_path(ENGINE_BENCH_ENV))
}

/// [`engine_bench_script`] from `places`, with `script` the value of `FACERET_ENGINE_BENCH`.
pub fn engine_bench_script_in(places: &Places, script: Option<PathBuf>) -> Result<PathBuf, String> {
    if let Some(script) = script {
        return if script.is_file() {
            Ok(script)
        } else {
            Err(format!(
                "{ENGINE_BENCH_ENV}={} is not a file; point it at tests/engine_bench.py of a \
                 faceret checkout, or pass --no-python",
                script.display()
            ))
        };
    }
    places
        .candidates(ENGINE_BENCH, Some(ENGINE_BENCH_BESIDE))
        .into_iter()
        .find(|p| p.is_file())
        .ok_or_else(|| {
            format!(
                "the companion script was not found ({}); set {ENGINE_BENCH_ENV} to \
                 tests/engine_bench.py of a faceret checkout, or pass --no-python",
                places.described(ENGINE_BENCH)
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"{}").unwrap();
    }

    fn program_in(dir: PathBuf) -> Places {
        std::fs::create_dir_all(&dir).unwrap();
        Places {
            program_dir: Some(dir),
        }
    }

    #[test]
    fn the_demo_bundle_is_found_above_the_program_or_named_by_the_variable() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        touch(&root.join("checkout/models/demo/faceret.json"));
        let places = program_in(root.join("checkout/target/release"));
        assert_eq!(
            demo_bundle_in(&places, None).unwrap(),
            root.join("checkout/models/demo")
        );
        touch(&root.join("mine/demo/faceret.json"));
        assert_eq!(
            demo_bundle_in(&places, Some(root.join("mine"))).unwrap(),
            root.join("mine/demo")
        );
        // A variable naming no bundle is an error, not a fallback.
        std::fs::create_dir_all(root.join("elsewhere")).unwrap();
        let e = demo_bundle_in(&places, Some(root.join("elsewhere")))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("FACERET_MODELS=") && e.contains("--model"),
            "{e}"
        );
        let lost = program_in(root.join("bin"));
        touch(&root.join("bin/elsewhere/models/demo/faceret.json"));
        let e = demo_bundle_in(&lost, None).unwrap_err().to_string();
        for part in ["bin", "--model", "FACERET_MODELS", "never searched"] {
            assert!(e.contains(part), "{part}: {e}");
        }
    }

    #[test]
    fn the_bench_script_is_found_beside_the_program_or_in_its_checkout() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        let places = program_in(root.join("checkout/target/release"));
        let e = engine_bench_script_in(&places, None).unwrap_err();
        assert!(
            e.contains("FACERET_ENGINE_BENCH") && e.contains("--no-python"),
            "{e}"
        );
        touch(&root.join("checkout/tests/engine_bench.py"));
        assert_eq!(
            engine_bench_script_in(&places, None).unwrap(),
            root.join("checkout/tests/engine_bench.py")
        );
        touch(&root.join("checkout/target/release/engine_bench.py"));
        assert_eq!(
            engine_bench_script_in(&places, None).unwrap(),
            root.join("checkout/target/release/engine_bench.py")
        );
        let e = engine_bench_script_in(&places, Some(root.join("nope.py"))).unwrap_err();
        assert!(e.contains("nope.py"), "{e}");
    }
}
