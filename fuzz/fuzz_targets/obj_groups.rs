//! The OBJ group path: `o`, `g` and `usemtl` lines (any names, any order, between faces) →
//! parts → the pieces `inspect`, `run --source-part` and the trainer's part choice list →
//! each piece's region. No panic, at most `MAX_PARTS` parts, and every part and region within
//! the mesh.
//!
//! Input: lines; each becomes a statement chosen by its first byte (`g`, `o`, `usemtl`, a bare
//! `g`, or a face), its other bytes the name, after four fixed vertices.
#![no_main]

use std::path::Path;

use faceret::io::obj::{parse_obj_bytes, MAX_PARTS};
use faceret::io::region::{face_piece, pieces, select_piece};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut text = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n".to_vec();
    for line in data.split(|&b| b == b'\n') {
        let Some((&kind, name)) = line.split_first() else {
            continue;
        };
        let keyword: &[u8] = match kind % 6 {
            0 => b"g ",
            1 => b"o ",
            2 => b"usemtl ",
            3 => b"g",
            4 => b"f 1 2 3 ",
            _ => b"f 2 4 3 # ",
        };
        text.extend_from_slice(keyword);
        text.extend_from_slice(name);
        text.extend_from_slice(b"\nf 1 2 3\n");
    }
    let Ok(mesh) = parse_obj_bytes(&text, Path::new("groups.obj")) else {
        return;
    };
    assert!(mesh.parts.len() <= MAX_PARTS);
    let triangles: usize = mesh.parts.iter().map(|p| p.triangle_count).sum();
    assert_eq!(
        triangles,
        mesh.triangle_count(),
        "the parts cover every triangle"
    );
    let list = pieces(&mesh);
    let _ = face_piece(&mesh, &list);
    for piece in &list {
        if let Ok(region) = select_piece(&mesh, piece) {
            assert!(region
                .to_full
                .iter()
                .all(|&v| (v as usize) < mesh.vertex_count()));
        }
    }
});
