//! `faceret_py`: the Python binding of the faceret library, so the trainer reads the same
//! files and computes the same landmarks, pooling tables and face parts as the engine — with
//! the engine's own code, not a second implementation kept equal by tests.
//!
//! It exposes what `python/faceret_train/core` needs and nothing of the network: readers
//! (OBJ, glTF/GLB with meshopt and quantisation, FBX through Blender, OBJ sequences, Live Link
//! Face CSV), landmark files and the 88 landmarks, the pooling tables, the pieces and regions
//! of a mesh, and blendshape names. Every library error becomes `faceret_py.FaceretError`
//! with the library's message (it names the file and the problem); the Python adapter
//! (`faceret_train.core.native`) re-raises it as the trainer's `FaceretError`.
//!
//! Built and installed by `scripts/setup.sh` (`pip install ./crates/faceret-py`, maturin).

mod convert;

use std::path::PathBuf;

use faceret::io::region::{self, Piece, Region};
use faceret::landmarks::LandmarkFile;
use faceret::tables::{NeighborTable, PoolingTables};
use numpy::PyReadonlyArray2;
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use convert::{
    animation_to_py, edges_from_py, indices_from_py, indices_to_py, mesh_from_py, mesh_to_py,
    points_from_py, rows_to_py,
};

create_exception!(
    faceret_py,
    FaceretError,
    PyException,
    "An error of the faceret library: its message names the file and the problem."
);

/// A file's mesh (None for curves only) and its animations, as dicts.
type SceneDicts<'py> = (Option<Bound<'py, PyDict>>, Vec<Bound<'py, PyDict>>);

/// A region's mesh and, per vertex, its index in the full mesh.
type RegionDicts<'py> = (Bound<'py, PyDict>, Bound<'py, PyAny>);

/// The library's error as a Python `FaceretError` with the same message.
fn error(e: faceret::Error) -> PyErr {
    FaceretError::new_err(e.to_string())
}

/// A `.gltf`/`.glb` file's mesh and animations (whatever its suffix), animations at `fps`.
#[pyfunction]
fn load_gltf<'py>(py: Python<'py>, path: PathBuf, fps: f32) -> PyResult<SceneDicts<'py>> {
    let scene = faceret::io::gltf::load_gltf(&path, fps).map_err(error)?;
    scene_to_py(py, scene)
}

/// An OBJ file's mesh (whatever its suffix).
#[pyfunction]
fn load_obj<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let mesh = faceret::io::obj::load_obj(&path).map_err(error)?;
    mesh_to_py(py, &mesh)
}

/// A folder of `.obj` frames: the first frame's mesh and the frames as one animation.
#[pyfunction]
fn load_obj_sequence<'py>(py: Python<'py>, path: PathBuf, fps: f32) -> PyResult<SceneDicts<'py>> {
    let scene = faceret::io::objseq::load_obj_sequence_fps(&path, fps).map_err(error)?;
    scene_to_py(py, scene)
}

fn scene_to_py<'py>(py: Python<'py>, scene: faceret::io::Scene) -> PyResult<SceneDicts<'py>> {
    let mesh = scene.mesh.as_ref().map(|m| mesh_to_py(py, m)).transpose()?;
    let animations = scene
        .animations
        .iter()
        .map(|a| animation_to_py(py, a))
        .collect::<PyResult<_>>()?;
    Ok((mesh, animations))
}

/// The mesh of OBJ bytes (`path` names them in errors), as the OBJ reader parses a file.
#[pyfunction]
fn parse_obj<'py>(py: Python<'py>, data: &[u8], path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let mesh = faceret::io::obj::parse_obj_bytes(data, &path).map_err(error)?;
    mesh_to_py(py, &mesh)
}

/// A Live Link Face CSV file's curves as an animation (whatever the file's suffix).
#[pyfunction]
fn load_livelink_csv<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let animation = faceret::io::livelink::load_livelink_csv(&path).map_err(error)?;
    animation_to_py(py, &animation)
}

/// Whether a Live Link Face column is a head or eye rotation rather than a blendshape curve.
#[pyfunction]
fn is_rotation(column: &str) -> bool {
    faceret::io::livelink::is_rotation(column)
}

/// The animation of Live Link Face CSV bytes (`path` names them in errors and the animation).
#[pyfunction]
fn parse_livelink_csv<'py>(
    py: Python<'py>,
    data: &[u8],
    path: PathBuf,
) -> PyResult<Bound<'py, PyDict>> {
    let animation = faceret::io::livelink::parse_livelink_bytes(data, &path).map_err(error)?;
    animation_to_py(py, &animation)
}

/// The rules deriving the 20 extra landmarks: `(name, [(ibug index, weight), ...])` each.
#[pyfunction]
fn extra_rules() -> Vec<(&'static str, Vec<(usize, f64)>)> {
    faceret::landmarks::EXTRA_RULES
        .iter()
        .map(|r| (r.name, r.terms.to_vec()))
        .collect()
}

/// A landmark file's `(scheme, indices, extra)`, read and checked by the library.
#[pyfunction]
fn load_landmark_file(path: PathBuf) -> PyResult<(String, Vec<i64>, Option<Vec<i64>>)> {
    let file = LandmarkFile::load(&path).map_err(error)?;
    Ok((file.scheme, file.indices, file.extra))
}

/// The 88 landmark vertices of a mesh with `positions` for a landmark file's 68 `indices`
/// and optional 20 `extra` (derived when absent); `context` names the file in errors.
#[pyfunction]
#[pyo3(signature = (indices, extra, positions, context))]
fn landmarks88<'py>(
    py: Python<'py>,
    indices: Vec<i64>,
    extra: Option<Vec<i64>>,
    positions: PyReadonlyArray2<'py, f32>,
    context: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let positions = points_from_py(&positions, context)?;
    let file = LandmarkFile {
        scheme: faceret::landmarks::SCHEME_IBUG68.to_string(),
        indices,
        extra,
    };
    let all = file.landmarks88(&positions, context).map_err(error)?;
    Ok(indices_to_py(py, &all))
}

/// The 20 extra landmarks derived from the 68 ibug ones (`landmarks::EXTRA_RULES`).
#[pyfunction]
fn derive_extra<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    ibug: Vec<i64>,
) -> PyResult<Bound<'py, PyAny>> {
    let positions = points_from_py(&positions, "derived landmarks")?;
    let ibug = indices_from_py(&ibug, "derived landmarks")?;
    let extra = faceret::landmarks::derive_extra(&positions, &ibug).map_err(error)?;
    Ok(indices_to_py(py, &extra))
}

/// A neighbour table as `(indices, weights)` arrays of shape (N, width).
fn neighbors_to_py<'py>(
    py: Python<'py>,
    table: &NeighborTable,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let indices = table.indices.iter().map(|&i| i64::from(i)).collect();
    let weights = numpy::PyArray1::from_vec(py, table.weights.clone());
    let rows = table.node_count();
    Ok((
        rows_to_py(py, indices, table.width)?,
        numpy::PyArrayMethods::reshape(&weights, [rows, table.width])?.into_any(),
    ))
}

/// Positions, unique (low, high) edges and landmark vertices: what the tables are made from.
type Graph = (Vec<[f32; 3]>, Vec<(u32, u32)>, Vec<u32>);

/// A rest mesh's positions, edges and landmarks for the tables, each checked as it converts.
fn graph_from_py(
    positions: &PyReadonlyArray2<'_, f32>,
    edges: &PyReadonlyArray2<'_, i64>,
    landmarks: &[i64],
) -> PyResult<Graph> {
    Ok((
        points_from_py(positions, "pooling tables")?,
        edges_from_py(edges, "pooling tables: edge")?,
        indices_from_py(landmarks, "pooling tables: landmark")?,
    ))
}

/// The pooling tables of a rest mesh (`positions`, unique (low, high) `edges`) and its
/// landmarks, as a dict of arrays named as `faceret_train.core.tables.PoolingTables`' fields.
#[pyfunction]
fn pooling_tables<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    edges: PyReadonlyArray2<'py, i64>,
    landmarks: Vec<i64>,
) -> PyResult<Bound<'py, PyDict>> {
    let (positions, edges, landmarks) = graph_from_py(&positions, &edges, &landmarks)?;
    let t = PoolingTables::compute(&positions, &edges, &landmarks).map_err(error)?;
    let d = PyDict::new(py);
    d.set_item("landmarks", indices_to_py(py, &t.landmarks))?;
    d.set_item("assignment", indices_to_py(py, &t.assignment))?;
    d.set_item("region_sizes", indices_to_py(py, &t.region_sizes))?;
    d.set_item(
        "pool_weights",
        numpy::PyArray1::from_vec(py, t.pool_weights.clone()),
    )?;
    let adjacency = t
        .pooled_adjacency
        .iter()
        .flat_map(|&(k, j, c)| [k, j, c].map(i64::from))
        .collect();
    d.set_item("pooled_adjacency", rows_to_py(py, adjacency, 3)?)?;
    d.set_item("mesh_neighbors", neighbors_to_py(py, &t.mesh_neighbors)?)?;
    d.set_item(
        "pooled_neighbors",
        neighbors_to_py(py, &t.pooled_neighbors)?,
    )?;
    Ok(d)
}

/// The neighbour table of `n` nodes with unique (low, high) `edges`: `(indices, weights)`.
#[pyfunction]
fn neighbor_table<'py>(
    py: Python<'py>,
    n: usize,
    edges: PyReadonlyArray2<'py, i64>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let edges = edges_from_py(&edges, "neighbour table: edge")?;
    let table = NeighborTable::from_edges(n, &edges).map_err(error)?;
    neighbors_to_py(py, &table)
}

/// The nearest landmark (its index) of each vertex, ties by hops then index.
#[pyfunction]
fn assign_regions<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    edges: PyReadonlyArray2<'py, i64>,
    landmarks: Vec<i64>,
) -> PyResult<Bound<'py, PyAny>> {
    let (positions, edges, landmarks) = graph_from_py(&positions, &edges, &landmarks)?;
    if let Some(&bad) = landmarks.iter().find(|&&l| l as usize >= positions.len()) {
        return Err(FaceretError::new_err(format!(
            "pooling tables: landmark vertex {bad} is past the mesh ({} vertices)",
            positions.len()
        )));
    }
    let v = positions.len() as u32;
    if edges.iter().any(|&(a, b)| a >= v || b >= v) {
        return Err(FaceretError::new_err(
            "pooling tables: an edge is not a pair of mesh vertices",
        ));
    }
    let assignment = faceret::tables::assign_regions(&positions, &edges, &landmarks);
    Ok(indices_to_py(py, &assignment))
}

/// The pieces of a mesh (a glTF mesh as one node instances it, an OBJ object/group), as
/// dicts named as `faceret_train.core.region.Piece`'s fields.
#[pyfunction]
fn pieces<'py>(py: Python<'py>, mesh: &Bound<'py, PyAny>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let mesh = mesh_from_py(mesh)?;
    region::pieces(&mesh)
        .iter()
        .map(|p| {
            let d = PyDict::new(py);
            d.set_item("name", &p.name)?;
            d.set_item("node", &p.node)?;
            d.set_item("parts", p.parts.clone())?;
            d.set_item("vertices", p.vertices)?;
            d.set_item("triangles", p.triangles)?;
            d.set_item("morph_targets", p.morph_targets.clone())?;
            d.set_item("moving_targets", region::moving_targets(&mesh, p))?;
            Ok(d)
        })
        .collect()
}

/// The piece that carries the face's morph targets (`io::region::face_piece`), if any.
#[pyfunction]
fn face_piece(mesh: &Bound<'_, PyAny>) -> PyResult<Option<usize>> {
    let mesh = mesh_from_py(mesh)?;
    let found = region::pieces(&mesh);
    Ok(region::face_piece(&mesh, &found))
}

fn region_to_py<'py>(py: Python<'py>, r: &Region) -> PyResult<RegionDicts<'py>> {
    Ok((mesh_to_py(py, &r.mesh)?, indices_to_py(py, &r.to_full)))
}

/// The region of the parts `names` match: `(mesh, to_full)`.
#[pyfunction]
fn select_parts<'py>(
    py: Python<'py>,
    mesh: &Bound<'py, PyAny>,
    names: Vec<String>,
) -> PyResult<RegionDicts<'py>> {
    let mesh = mesh_from_py(mesh)?;
    let r = region::select_parts(&mesh, &names).map_err(error)?;
    region_to_py(py, &r)
}

/// The indices of the parts one of `names` matches (mesh, node, part, object, group or
/// material name, exactly), as `select_parts` matches them.
#[pyfunction]
fn matching_parts(mesh: &Bound<'_, PyAny>, names: Vec<String>) -> PyResult<Vec<usize>> {
    let mesh = mesh_from_py(mesh)?;
    Ok(region::matching_parts(&mesh, &names))
}

/// The region of the piece named `name` made of `parts`: `(mesh, to_full)`.
#[pyfunction]
fn select_piece<'py>(
    py: Python<'py>,
    mesh: &Bound<'py, PyAny>,
    name: String,
    parts: Vec<usize>,
) -> PyResult<RegionDicts<'py>> {
    let mesh = mesh_from_py(mesh)?;
    let piece = Piece {
        name,
        node: None,
        parts,
        vertices: 0,
        triangles: 0,
        morph_targets: Vec::new(),
    };
    let r = region::select_piece(&mesh, &piece).map_err(error)?;
    region_to_py(py, &r)
}

/// The edge-connected component holding `vertex` (the largest when None): `(mesh, to_full)`.
#[pyfunction]
#[pyo3(signature = (mesh, vertex=None))]
fn select_component<'py>(
    py: Python<'py>,
    mesh: &Bound<'py, PyAny>,
    vertex: Option<u32>,
) -> PyResult<RegionDicts<'py>> {
    let mesh = mesh_from_py(mesh)?;
    let r = region::select_component(&mesh, vertex).map_err(error)?;
    region_to_py(py, &r)
}

/// The brow-middle-to-chin distance of a face in mesh units (`output::units::face_height`;
/// `landmarks`: the 68 ibug ones or all 88).
#[pyfunction]
fn face_height(positions: PyReadonlyArray2<'_, f32>, landmarks: Vec<i64>) -> PyResult<f64> {
    let positions = points_from_py(&positions, "face size")?;
    let landmarks = indices_from_py(&landmarks, "face size: landmark")?;
    faceret::output::units::face_height(&positions, &landmarks).map_err(error)
}

/// The unit (`m`, `cm`, `mm`) in which a face `height` units tall is a plausible face.
#[pyfunction]
fn units_from_height(height: f64) -> PyResult<String> {
    let metres = faceret::output::units::units_from_height(height).map_err(error)?;
    Ok(faceret::output::units::unit_name(metres))
}

/// A blendshape name's canonical key (ARKit, ICT `_L`/`_R`, prefixes): `names::canonical_name`.
#[pyfunction]
fn canonical_name(name: &str) -> String {
    faceret::names::canonical_name(name)
}

/// The (curve index, morph target index) pairs binding animation curves to a rig's targets
/// (`names::bind_curves`: exact name, canonical key, then split left/right shapes).
#[pyfunction]
fn bind_curves(curve_names: Vec<String>, rig_names: Vec<String>) -> PyResult<Vec<(usize, usize)>> {
    // The binding reads the rig's target names only.
    let rig = faceret::Mesh {
        positions: Vec::new(),
        triangles: Vec::new(),
        parts: Vec::new(),
        morph_targets: rig_names
            .into_iter()
            .map(|name| faceret::MorphTarget {
                name,
                deltas: Vec::new(),
            })
            .collect(),
    };
    let binding = faceret::names::bind_curves(&curve_names, &rig).map_err(error)?;
    Ok(binding.pairs)
}

#[pymodule]
fn faceret_py(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FaceretError", m.py().get_type::<FaceretError>())?;
    m.add_function(wrap_pyfunction!(load_gltf, m)?)?;
    m.add_function(wrap_pyfunction!(load_obj, m)?)?;
    m.add_function(wrap_pyfunction!(load_obj_sequence, m)?)?;
    m.add_function(wrap_pyfunction!(parse_obj, m)?)?;
    m.add_function(wrap_pyfunction!(load_livelink_csv, m)?)?;
    m.add_function(wrap_pyfunction!(parse_livelink_csv, m)?)?;
    m.add_function(wrap_pyfunction!(is_rotation, m)?)?;
    m.add_function(wrap_pyfunction!(extra_rules, m)?)?;
    m.add_function(wrap_pyfunction!(load_landmark_file, m)?)?;
    m.add_function(wrap_pyfunction!(landmarks88, m)?)?;
    m.add_function(wrap_pyfunction!(derive_extra, m)?)?;
    m.add_function(wrap_pyfunction!(pooling_tables, m)?)?;
    m.add_function(wrap_pyfunction!(neighbor_table, m)?)?;
    m.add_function(wrap_pyfunction!(assign_regions, m)?)?;
    m.add_function(wrap_pyfunction!(pieces, m)?)?;
    m.add_function(wrap_pyfunction!(face_piece, m)?)?;
    m.add_function(wrap_pyfunction!(select_parts, m)?)?;
    m.add_function(wrap_pyfunction!(matching_parts, m)?)?;
    m.add_function(wrap_pyfunction!(select_piece, m)?)?;
    m.add_function(wrap_pyfunction!(select_component, m)?)?;
    m.add_function(wrap_pyfunction!(face_height, m)?)?;
    m.add_function(wrap_pyfunction!(units_from_height, m)?)?;
    m.add_function(wrap_pyfunction!(canonical_name, m)?)?;
    m.add_function(wrap_pyfunction!(bind_curves, m)?)?;
    // The glTF reader's budget: a file may decode at most FLOOR + PER_BYTE × its size values.
    m.add(
        "GLTF_BUDGET_FLOOR_VALUES",
        faceret::io::gltf::BUDGET_FLOOR_VALUES,
    )?;
    m.add(
        "GLTF_BUDGET_VALUES_PER_BYTE",
        faceret::io::gltf::BUDGET_VALUES_PER_BYTE,
    )?;
    m.add("OBJ_MAX_PARTS", faceret::io::obj::MAX_PARTS)?;
    m.add("LIVELINK_MAX_COLUMNS", faceret::io::livelink::MAX_COLUMNS)?;
    m.add("MAX_NEIGHBOURS", faceret::tables::MAX_NEIGHBOURS)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
