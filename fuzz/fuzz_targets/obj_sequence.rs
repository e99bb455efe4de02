//! A folder of OBJ frames. The input is split at lines `%%` into files: each chunk's first
//! line is its file name (reduced to `[A-Za-z0-9_.-]`, `.obj` appended), the rest its text.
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
    let dir = scratch().path().join("frames");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir(&dir).expect("the frames folder");
    let text = String::from_utf8_lossy(data);
    let mut files = 0;
    for chunk in text.split("\n%%\n").take(16) {
        let (name, body) = chunk.split_once('\n').unwrap_or((chunk, ""));
        let name: String = name
            .chars()
            .filter(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-'))
            .take(40)
            .collect();
        std::fs::write(dir.join(format!("{name}.obj")), body).expect("a frame file");
        files += 1;
    }
    if let Ok(scene) = faceret::io::objseq::load_obj_sequence(&dir) {
        let mesh = scene.mesh.expect("a sequence has a mesh");
        let frames = scene.animations[0].frame_count();
        assert!(
            frames >= 1 && frames <= files,
            "{frames} frames of {files} files"
        );
        mesh.validate("fuzz")
            .expect("the first frame is a valid mesh");
    }
});
