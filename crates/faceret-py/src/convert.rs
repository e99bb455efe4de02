//! Meshes, animations and index arrays between the library's types and Python's: numpy arrays
//! for everything per vertex or per frame (copied once, in the dtype `faceret_train.core`
//! keeps: float32 positions, int64 indices), dicts for the rest. The Python side
//! (`faceret_train.core.native`) turns the dicts into its dataclasses.

use crate::FaceretError;
use faceret::animation::AnimationData;
use faceret::mesh::{GltfSource, Mesh, MorphTarget, Part};
use faceret::Animation;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// (N, 3) float32 array of `points`.
pub fn points_to_py<'py>(py: Python<'py>, points: &[[f32; 3]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([points.len(), 3])?
        .into_any())
}

/// (N,) int64 array of `indices`.
pub fn indices_to_py<'py>(py: Python<'py>, indices: &[u32]) -> Bound<'py, PyAny> {
    let wide: Vec<i64> = indices.iter().map(|&i| i64::from(i)).collect();
    PyArray1::from_vec(py, wide).into_any()
}

/// (N, `width`) int64 array of row-major `values`.
pub fn rows_to_py<'py>(
    py: Python<'py>,
    values: Vec<i64>,
    width: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let rows = values.len().checked_div(width).unwrap_or(0);
    Ok(PyArray1::from_vec(py, values)
        .reshape([rows, width])?
        .into_any())
}

/// Points from an (N, 3) float32 C-ordered array.
pub fn points_from_py(array: &PyReadonlyArray2<'_, f32>, what: &str) -> PyResult<Vec<[f32; 3]>> {
    if array.shape()[1] != 3 {
        return Err(FaceretError::new_err(format!(
            "{what}: expected an (N, 3) array"
        )));
    }
    let flat = array
        .as_slice()
        .map_err(|_| FaceretError::new_err(format!("{what}: expected a C-ordered array")))?;
    Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// Vertex indices from Python integers; a negative or too large one is `what`'s error.
pub fn indices_from_py(values: &[i64], what: &str) -> PyResult<Vec<u32>> {
    values
        .iter()
        .map(|&v| {
            u32::try_from(v)
                .map_err(|_| FaceretError::new_err(format!("{what}: {v} is not a vertex index")))
        })
        .collect()
}

/// (low, high) pairs from an (E, 2) int64 C-ordered array.
pub fn edges_from_py(array: &PyReadonlyArray2<'_, i64>, what: &str) -> PyResult<Vec<(u32, u32)>> {
    if array.shape()[1] != 2 && array.len() != 0 {
        return Err(FaceretError::new_err(format!(
            "{what}: expected an (E, 2) array"
        )));
    }
    let flat = array
        .as_slice()
        .map_err(|_| FaceretError::new_err(format!("{what}: expected a C-ordered array")))?;
    let indices = indices_from_py(flat, what)?;
    Ok(indices.chunks_exact(2).map(|c| (c[0], c[1])).collect())
}

/// A mesh as a dict: `positions` (V, 3) float32, `triangles` (T, 3) int64, `parts` (dicts),
/// `morph_names`, `morph_deltas` (M, V, 3) float32.
pub fn mesh_to_py<'py>(py: Python<'py>, mesh: &Mesh) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("positions", points_to_py(py, &mesh.positions)?)?;
    let triangles: Vec<i64> = mesh
        .triangles
        .iter()
        .flatten()
        .map(|&i| i64::from(i))
        .collect();
    d.set_item("triangles", rows_to_py(py, triangles, 3)?)?;
    let parts = PyList::empty(py);
    for part in &mesh.parts {
        parts.append(part_to_py(py, part)?)?;
    }
    d.set_item("parts", parts)?;
    let names: Vec<&str> = mesh.morph_targets.iter().map(|t| t.name.as_str()).collect();
    d.set_item("morph_names", names)?;
    let flat: Vec<f32> = mesh
        .morph_targets
        .iter()
        .flat_map(|t| t.deltas.iter().flatten().copied())
        .collect();
    let deltas =
        PyArray1::from_vec(py, flat).reshape([mesh.morph_targets.len(), mesh.vertex_count(), 3])?;
    d.set_item("morph_deltas", deltas)?;
    Ok(d)
}

fn part_to_py<'py>(py: Python<'py>, part: &Part) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("name", &part.name)?;
    d.set_item("material", &part.material)?;
    d.set_item("first_triangle", part.first_triangle)?;
    d.set_item("triangle_count", part.triangle_count)?;
    match &part.gltf {
        Some(g) => d.set_item("gltf", gltf_source_to_py(py, g)?)?,
        None => d.set_item("gltf", py.None())?,
    }
    Ok(d)
}

fn gltf_source_to_py<'py>(py: Python<'py>, g: &GltfSource) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("node", g.node)?;
    d.set_item("node_name", &g.node_name)?;
    d.set_item("mesh", g.mesh)?;
    d.set_item("mesh_name", &g.mesh_name)?;
    d.set_item("primitive", g.primitive)?;
    d.set_item("skin", g.skin)?;
    d.set_item("first_vertex", g.first_vertex)?;
    d.set_item("vertex_count", g.vertex_count)?;
    d.set_item("transform", g.transform.to_vec())?;
    d.set_item("targets", g.targets.clone())?;
    Ok(d)
}

/// An animation as a dict: `name`, `fps`, and `curve_names` + `weights` (F, K) float32, or
/// `shapes` (F, V, 3) float32.
pub fn animation_to_py<'py>(
    py: Python<'py>,
    animation: &Animation,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("name", &animation.name)?;
    d.set_item("fps", animation.fps)?;
    match &animation.data {
        AnimationData::Weights { names, values } => {
            d.set_item("curve_names", names.clone())?;
            let frames = values.len().checked_div(names.len()).unwrap_or(0);
            let weights = PyArray1::from_vec(py, values.clone()).reshape([frames, names.len()])?;
            d.set_item("weights", weights)?;
        }
        AnimationData::Shapes {
            vertex_count,
            positions,
        } => {
            let frames = positions.len().checked_div(*vertex_count).unwrap_or(0);
            let flat: Vec<f32> = positions.iter().flatten().copied().collect();
            let shapes = PyArray1::from_vec(py, flat).reshape([frames, *vertex_count, 3])?;
            d.set_item("shapes", shapes)?;
        }
    }
    Ok(d)
}

/// A library mesh from a `faceret_train.core.mesh.Mesh` (read by attribute: `positions`
/// (V, 3) float32 and `triangles` (T, 3) int64, C-ordered; `parts`; `morph_names`;
/// `morph_deltas` (M, V, 3) float32).
pub fn mesh_from_py(mesh: &Bound<'_, PyAny>) -> PyResult<Mesh> {
    let positions: PyReadonlyArray2<'_, f32> = mesh.getattr("positions")?.extract()?;
    let positions = points_from_py(&positions, "mesh positions")?;
    let triangles: PyReadonlyArray2<'_, i64> = mesh.getattr("triangles")?.extract()?;
    if triangles.shape()[1] != 3 && triangles.len() != 0 {
        return Err(FaceretError::new_err(
            "mesh triangles: expected a (T, 3) array",
        ));
    }
    let flat = triangles
        .as_slice()
        .map_err(|_| FaceretError::new_err("mesh triangles: expected a C-ordered array"))?;
    let triangles = indices_from_py(flat, "mesh triangles")?
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let mut parts = Vec::new();
    for part in mesh.getattr("parts")?.try_iter()? {
        parts.push(part_from_py(&part?)?);
    }
    let names: Vec<String> = mesh.getattr("morph_names")?.extract()?;
    let morph_targets = morph_targets_from_py(mesh, names, positions.len())?;
    Ok(Mesh {
        positions,
        triangles,
        parts,
        morph_targets,
    })
}

fn morph_targets_from_py(
    mesh: &Bound<'_, PyAny>,
    names: Vec<String>,
    vertex_count: usize,
) -> PyResult<Vec<MorphTarget>> {
    if names.is_empty() {
        return Ok(Vec::new());
    }
    let deltas: numpy::PyReadonlyArray3<'_, f32> = mesh.getattr("morph_deltas")?.extract()?;
    if deltas.shape() != [names.len(), vertex_count, 3] {
        return Err(FaceretError::new_err(
            "morph targets: expected an (M, V, 3) array matching the names and the mesh",
        ));
    }
    let flat = deltas
        .as_slice()
        .map_err(|_| FaceretError::new_err("morph targets: expected a C-ordered array"))?;
    Ok(names
        .into_iter()
        .zip(flat.chunks_exact(vertex_count * 3))
        .map(|(name, d)| MorphTarget {
            name,
            deltas: d.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        })
        .collect())
}

fn part_from_py(part: &Bound<'_, PyAny>) -> PyResult<Part> {
    let gltf = part.getattr("gltf")?;
    let gltf = if gltf.is_none() {
        None
    } else {
        let transform: Vec<f32> = gltf.getattr("transform")?.extract()?;
        let transform: [f32; 16] = transform
            .try_into()
            .map_err(|_| FaceretError::new_err("glTF source: transform must have 16 numbers"))?;
        Some(GltfSource {
            node: gltf.getattr("node")?.extract()?,
            node_name: gltf.getattr("node_name")?.extract()?,
            mesh: gltf.getattr("mesh")?.extract()?,
            mesh_name: gltf.getattr("mesh_name")?.extract()?,
            primitive: gltf.getattr("primitive")?.extract()?,
            skin: gltf.getattr("skin")?.extract()?,
            first_vertex: gltf.getattr("first_vertex")?.extract()?,
            vertex_count: gltf.getattr("vertex_count")?.extract()?,
            transform,
            targets: gltf.getattr("targets")?.extract()?,
        })
    };
    Ok(Part {
        name: part.getattr("name")?.extract()?,
        material: part.getattr("material")?.extract()?,
        first_triangle: part.getattr("first_triangle")?.extract()?,
        triangle_count: part.getattr("triangle_count")?.extract()?,
        gltf,
    })
}
