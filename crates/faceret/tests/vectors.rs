//! The pooling tables computed here must be bit-identical to the ones the Python side wrote
//! into tests/vectors/ (python -m faceret_train.vectors).

use std::path::{Path, PathBuf};

use faceret::landmarks::LandmarkFile;
use faceret::tables::PoolingTables;
use faceret::Mesh;
use serde_json::Value;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read_vector(name: &str) -> Value {
    let path = repo_root().join("tests/vectors").join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (run python -m faceret_train.vectors)",
            path.display()
        )
    });
    serde_json::from_str(&text).expect("vector JSON")
}

fn inline_mesh(v: &Value) -> Mesh {
    let positions: Vec<[f32; 3]> = serde_json::from_value(v["positions"].clone()).unwrap();
    let triangles: Vec<[u32; 3]> = serde_json::from_value(v["triangles"].clone()).unwrap();
    Mesh {
        positions,
        triangles,
        ..Mesh::default()
    }
}

fn check(vector: &Value, mesh: &Mesh, landmarks: &LandmarkFile) {
    let expected: PoolingTables = serde_json::from_value(vector["tables"].clone()).unwrap();
    let lm = landmarks.landmarks88(&mesh.positions, "vector").unwrap();
    let got = PoolingTables::compute(&mesh.positions, &mesh.edges(), &lm).unwrap();
    assert_eq!(got.landmarks, expected.landmarks, "landmarks");
    assert_eq!(got.assignment, expected.assignment, "assignment");
    assert_eq!(got.region_sizes, expected.region_sizes, "region sizes");
    assert_eq!(got.pooled_adjacency, expected.pooled_adjacency, "P A P^T");
    assert_eq!(got.mesh_neighbors.indices, expected.mesh_neighbors.indices);
    assert_eq!(
        got.pooled_neighbors.indices,
        expected.pooled_neighbors.indices
    );
    // Bit-identical floats, not merely close.
    let bits = |w: &[f32]| w.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&got.pool_weights), bits(&expected.pool_weights));
    assert_eq!(
        bits(&got.mesh_neighbors.weights),
        bits(&expected.mesh_neighbors.weights)
    );
    assert_eq!(
        bits(&got.pooled_neighbors.weights),
        bits(&expected.pooled_neighbors.weights)
    );
    assert_eq!(got, expected);
}

#[test]
fn grid_vector_matches_python() {
    let v = read_vector("grid_tables.json");
    let mesh = inline_mesh(&v["mesh"]);
    let indices: Vec<u32> = serde_json::from_value(v["landmarks68"].clone()).unwrap();
    check(&v, &mesh, &LandmarkFile::new(indices, None));
}

fn file_vector(name: &str) {
    let v = read_vector(name);
    let root = repo_root();
    let mesh = faceret::io::load_mesh(&root.join(v["mesh"]["file"].as_str().unwrap())).unwrap();
    let lm = LandmarkFile::load(&root.join(v["landmarks_file"].as_str().unwrap())).unwrap();
    check(&v, &mesh, &lm);
}

#[test]
fn demo_source_vector_matches_python() {
    file_vector("demo_source_tables.json");
}

#[test]
fn demo_target_vector_matches_python() {
    file_vector("demo_target_tables.json");
}
