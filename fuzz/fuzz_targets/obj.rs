//! OBJ text → mesh; a mesh that parses also goes through the mesh neighbour table and, with
//! 88 or more vertices, the pooling tables on its first 88 vertices: no panic, bounded memory.
#![no_main]

use std::path::Path;

use faceret::landmarks::LANDMARK_COUNT;
use faceret::tables::{NeighborTable, PoolingTables};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.obj");
    let Ok(mesh) = faceret::io::obj::parse_obj_bytes(data, path) else {
        return;
    };
    mesh.validate("fuzz.obj")
        .expect("the reader returns only valid meshes");
    let edges = mesh.edges();
    let _ = NeighborTable::from_edges(mesh.vertex_count(), &edges);
    if mesh.vertex_count() >= LANDMARK_COUNT {
        let landmarks: Vec<u32> = (0..LANDMARK_COUNT as u32).collect();
        if let Ok(t) = PoolingTables::compute(&mesh.positions, &edges, &landmarks) {
            assert_eq!(t.assignment.len(), mesh.vertex_count());
        }
    }
});
