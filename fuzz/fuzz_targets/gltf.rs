//! glTF / GLB through the public reader (a file: `load_gltf` takes a path). Inputs starting
//! with the GLB magic are written as `fuzz.glb`, others as `fuzz.gltf` (JSON).
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

fn scratch() -> &'static tempfile::TempDir {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    // in memory when /dev/shm takes files, else the system's temporary folder
    DIR.get_or_init(|| {
        tempfile::tempdir_in("/dev/shm")
            .or_else(|_| tempfile::tempdir())
            .expect("a scratch folder")
    })
}

fuzz_target!(|data: &[u8]| {
    let name = if data.starts_with(b"glTF") {
        "fuzz.glb"
    } else {
        "fuzz.gltf"
    };
    let path = scratch().path().join(name);
    std::fs::write(&path, data).expect("the input file");
    if let Ok(scene) = faceret::io::gltf::load_gltf(&path, faceret::io::DEFAULT_FPS) {
        if let Some(mesh) = &scene.mesh {
            mesh.validate("fuzz")
                .expect("the reader returns only valid meshes");
        }
    }
});
