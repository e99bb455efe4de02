//! The scene's meshes as one [`Mesh`]: the scene's nodes walked with their world transforms
//! (a skinned mesh placed by its bind pose), every triangle primitive a [`Part`] with its
//! [`GltfSource`], morph targets merged by name across meshes.

use std::collections::HashMap;

use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use gltf::{Document, Semantic};
use nalgebra::{Matrix3, Matrix4, Vector3};

use super::accessors::{read_floats, read_indices, read_vec3};
use super::data::{Bytes, Fallible};
use crate::mesh::{GltfSource, Mesh, MorphTarget, Part};

pub(super) fn build_mesh(document: &Document, data: &Bytes) -> Fallible<Mesh> {
    let nodes = scene_nodes(document);
    let worlds = Worlds::new(document, &nodes);
    let mut builder = MeshBuilder::default();
    for (node, world) in &nodes {
        let Some(mesh) = node.mesh() else { continue };
        let names = target_names(&mesh);
        data.budget.charge(names.len(), || {
            format!("naming the morph targets of mesh '{}'", mesh_name(&mesh))
        })?;
        for primitive in mesh.primitives() {
            let place = Placement {
                node,
                mesh: &mesh,
                world,
                names: &names,
                worlds: &worlds,
            };
            builder
                .add_primitive(&place, &primitive, data)
                .map_err(|m| {
                    let mesh_name = mesh_name(&mesh);
                    format!("mesh '{mesh_name}' primitive {}: {m}", primitive.index())
                })?;
        }
    }
    if builder.mesh.triangles.is_empty() {
        return Err("no triangle mesh primitive with POSITION".into());
    }
    Ok(builder.finish())
}

/// The roots of the default scene (or the first, or every node no node has as a child).
fn scene_roots(document: &Document) -> Vec<gltf::Node<'_>> {
    match document
        .default_scene()
        .or_else(|| document.scenes().next())
    {
        Some(scene) => scene.nodes().collect(),
        None => parentless_nodes(document),
    }
}

fn parentless_nodes(document: &Document) -> Vec<gltf::Node<'_>> {
    let mut is_child = vec![false; document.nodes().len()];
    for child in document.nodes().flat_map(|n| n.children()) {
        is_child[child.index()] = true;
    }
    document.nodes().filter(|n| !is_child[n.index()]).collect()
}

/// Every node of the scene with its world transform, parents first.
fn scene_nodes(document: &Document) -> Vec<(gltf::Node<'_>, Matrix4<f32>)> {
    traverse(document, scene_roots(document))
}

/// Depth-first from `roots`, parents first, children in order. Iterative, and each node is
/// visited once, so a deep or cyclic (invalid) hierarchy cannot overflow the stack.
fn traverse<'a>(
    document: &'a Document,
    roots: Vec<gltf::Node<'a>>,
) -> Vec<(gltf::Node<'a>, Matrix4<f32>)> {
    let mut visited = vec![false; document.nodes().len()];
    let mut stack: Vec<(gltf::Node, Matrix4<f32>)> = roots
        .into_iter()
        .rev()
        .map(|n| (n, Matrix4::identity()))
        .collect();
    let mut out = Vec::new();
    while let Some((node, parent)) = stack.pop() {
        if std::mem::replace(&mut visited[node.index()], true) {
            continue;
        }
        let world = parent * local_matrix(&node);
        let children: Vec<_> = node.children().collect();
        stack.extend(children.into_iter().rev().map(|c| (c, world)));
        out.push((node, world));
    }
    out
}

fn local_matrix(node: &gltf::Node) -> Matrix4<f32> {
    Matrix4::from(node.transform().matrix())
}

/// World transforms of every node, for skin joints: as in the scene where the scene holds the
/// node, else down from the nodes without a parent, else (a cycle) the node's own transform.
struct Worlds {
    scene: Vec<Option<Matrix4<f32>>>,
    all: Vec<Option<Matrix4<f32>>>,
    local: Vec<Matrix4<f32>>,
}

impl Worlds {
    fn new(document: &Document, scene: &[(gltf::Node, Matrix4<f32>)]) -> Self {
        let n = document.nodes().len();
        let table = |list: &[(gltf::Node, Matrix4<f32>)]| {
            let mut t = vec![None; n];
            for (node, world) in list {
                t[node.index()] = Some(*world);
            }
            t
        };
        Worlds {
            scene: table(scene),
            all: table(&traverse(document, parentless_nodes(document))),
            local: document.nodes().map(|n| local_matrix(&n)).collect(),
        }
    }

    fn of(&self, node: usize) -> Matrix4<f32> {
        self.scene[node]
            .or(self.all[node])
            .unwrap_or(self.local[node])
    }
}

fn mesh_name(mesh: &gltf::Mesh) -> String {
    mesh.name()
        .map(str::to_string)
        .unwrap_or_else(|| format!("mesh{}", mesh.index()))
}

/// Morph target names of a mesh from `extras.targetNames` (the de-facto convention of
/// Blender and three.js), `target{i}` where missing, made unique within the mesh.
pub(super) fn target_names(mesh: &gltf::Mesh) -> Vec<String> {
    let count = mesh
        .primitives()
        .map(|p| p.morph_targets().count())
        .max()
        .unwrap_or(0);
    let extras: Vec<Option<String>> = mesh
        .extras()
        .as_ref()
        .and_then(|raw| serde_json::from_str::<serde_json::Value>(raw.get()).ok())
        .and_then(|v| v.get("targetNames").and_then(|n| n.as_array().cloned()))
        .unwrap_or_default()
        .into_iter()
        .map(|n| n.as_str().filter(|s| !s.is_empty()).map(str::to_string))
        .collect();
    let mut names: Vec<String> = Vec::with_capacity(count);
    let mut seen = std::collections::HashSet::new();
    for i in 0..count {
        let given = extras.get(i).cloned().flatten();
        let name = given.unwrap_or_else(|| format!("target{i}"));
        let name = if seen.contains(&name) {
            format!("{name}#{i}")
        } else {
            name
        };
        seen.insert(name.clone());
        names.push(name);
    }
    names
}

/// Where a mesh's primitives go: the node that instances it and the transforms around it.
struct Placement<'a, 'd> {
    node: &'a gltf::Node<'d>,
    mesh: &'a gltf::Mesh<'d>,
    world: &'a Matrix4<f32>,
    names: &'a [String],
    worlds: &'a Worlds,
}

#[derive(Default)]
struct MeshBuilder {
    mesh: Mesh,
    /// Morph target name → index in `mesh.morph_targets`.
    targets: HashMap<String, usize>,
}

impl MeshBuilder {
    fn add_primitive(
        &mut self,
        place: &Placement,
        primitive: &gltf::Primitive,
        data: &Bytes,
    ) -> Fallible<()> {
        let Some(position_accessor) = primitive.get(&Semantic::Positions) else {
            return Ok(());
        };
        if !matches!(
            primitive.mode(),
            Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
        ) {
            return Ok(());
        }
        let positions = read_vec3(&position_accessor, data)?;
        let triangles = primitive_triangles(primitive, positions.len(), data)?;
        if triangles.is_empty() {
            return Ok(());
        }
        let n = positions.len();
        let base = self.mesh.positions.len();
        let offset = u32::try_from(base + n)
            .map(|_| base as u32)
            .map_err(|_| "more than 2^32 vertices in all")?;
        data.budget.charge(3 * n + 3 * triangles.len(), || {
            format!("adding {n} vertices and {} triangles", triangles.len())
        })?;
        let transform = match place.node.skin() {
            Some(skin) => bind_pose(primitive, &skin, n, place.worlds, data)?,
            None => None,
        }
        .unwrap_or(*place.world);
        let targets = self.add_morph_targets(primitive, n, &transform, place.names, data)?;
        let linear = linear_part(&transform);
        let translation = Vector3::new(transform[(0, 3)], transform[(1, 3)], transform[(2, 3)]);
        self.mesh.positions.extend(positions.iter().map(|p| {
            let q = linear * Vector3::from(*p) + translation;
            [q.x, q.y, q.z]
        }));
        let mut matrix = [0.0f32; 16];
        matrix.copy_from_slice(transform.as_slice());
        self.mesh.parts.push(Part {
            name: format!("{}#{}", mesh_name(place.mesh), primitive.index()),
            material: primitive.material().name().map(str::to_string),
            first_triangle: self.mesh.triangles.len(),
            triangle_count: triangles.len(),
            gltf: Some(GltfSource {
                node: place.node.index(),
                node_name: place.node.name().map(str::to_string),
                mesh: place.mesh.index(),
                mesh_name: place.mesh.name().map(str::to_string),
                primitive: primitive.index(),
                skin: place.node.skin().map(|s| s.index()),
                first_vertex: base,
                vertex_count: n,
                transform: matrix,
                targets,
            }),
        });
        self.mesh
            .triangles
            .extend(triangles.into_iter().map(|t| t.map(|i| i + offset)));
        Ok(())
    }

    /// Makes sure every target the mesh names exists, then writes this primitive's position
    /// deltas at its vertex range `self.mesh.positions.len() ..` (before the positions
    /// themselves are appended). Returns the merged index of each of the mesh's targets.
    fn add_morph_targets(
        &mut self,
        primitive: &gltf::Primitive,
        vertex_count: usize,
        transform: &Matrix4<f32>,
        names: &[String],
        data: &Bytes,
    ) -> Fallible<Vec<usize>> {
        let base = self.mesh.positions.len();
        let targets = names
            .iter()
            .map(|name| self.target(name, base, data))
            .collect::<Fallible<Vec<usize>>>()?;
        // Every merged target is padded to the full vertex count in the end.
        data.budget
            .charge(3 * vertex_count * self.mesh.morph_targets.len(), || {
                format!(
                    "{} morph targets over {} more vertices",
                    self.mesh.morph_targets.len(),
                    vertex_count
                )
            })?;
        let linear = linear_part(transform);
        for (i, target) in primitive.morph_targets().enumerate() {
            let Some(accessor) = target.positions() else {
                continue;
            };
            let deltas = read_vec3(&accessor, data)?;
            if deltas.len() != vertex_count {
                return Err(format!(
                    "morph target {i} has {} offsets for {vertex_count} vertices",
                    deltas.len()
                ));
            }
            let Some(&t) = targets.get(i) else { continue };
            let out = &mut self.mesh.morph_targets[t].deltas;
            out.resize(base, [0.0; 3]);
            out.extend(deltas.iter().map(|d| {
                let q = linear * Vector3::from(*d);
                [q.x, q.y, q.z]
            }));
        }
        Ok(targets)
    }

    /// The merged target called `name`, made (zero over the first `base` vertices) if new.
    fn target(&mut self, name: &str, base: usize, data: &Bytes) -> Fallible<usize> {
        if let Some(&t) = self.targets.get(name) {
            return Ok(t);
        }
        data.budget
            .charge(3 * base, || format!("a new morph target '{name}'"))?;
        let t = self.mesh.morph_targets.len();
        self.mesh.morph_targets.push(MorphTarget {
            name: name.to_string(),
            deltas: Vec::new(),
        });
        self.targets.insert(name.to_string(), t);
        Ok(t)
    }

    /// Pads every morph target with zeros to the full vertex count.
    fn finish(mut self) -> Mesh {
        let n = self.mesh.positions.len();
        for target in &mut self.mesh.morph_targets {
            target.deltas.resize(n, [0.0; 3]);
        }
        self.mesh
    }
}

fn linear_part(m: &Matrix4<f32>) -> Matrix3<f32> {
    m.fixed_view::<3, 3>(0, 0).into_owned()
}

/// Where a skinned primitive sits in its bind pose: joint world × inverse bind matrix of the
/// joint with the largest total weight over the primitive's vertices (the first on ties). When
/// the file is in its bind pose every joint gives the same matrix, and this is exactly where
/// viewers draw the mesh; in a posed file it is the pose of the bone that carries it (the head,
/// for a face). `None` without joint weights (the caller uses the node's transform).
fn bind_pose(
    primitive: &gltf::Primitive,
    skin: &gltf::Skin,
    vertex_count: usize,
    worlds: &Worlds,
    data: &Bytes,
) -> Fallible<Option<Matrix4<f32>>> {
    let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
    let mut totals = vec![0f64; joints.len()];
    for set in 0.. {
        let (Some(joint_accessor), Some(weight_accessor)) = (
            primitive.get(&Semantic::Joints(set)),
            primitive.get(&Semantic::Weights(set)),
        ) else {
            break;
        };
        if !matches!(joint_accessor.data_type(), DataType::U8 | DataType::U16) {
            return Err(format!("JOINTS_{set} must hold unsigned bytes or shorts"));
        }
        let slots = read_floats(&joint_accessor, data, Dimensions::Vec4)?;
        let weights = read_floats(&weight_accessor, data, Dimensions::Vec4)?;
        if slots.len() != 4 * vertex_count || weights.len() != 4 * vertex_count {
            return Err(format!(
                "JOINTS_{set} / WEIGHTS_{set} hold {} / {} elements for {vertex_count} vertices",
                slots.len() / 4,
                weights.len() / 4
            ));
        }
        for (&slot, &weight) in slots.iter().zip(&weights) {
            // Zero, negative and NaN weights move nothing.
            if weight.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                continue;
            }
            let total = totals.get_mut(slot as usize).ok_or_else(|| {
                format!(
                    "JOINTS_{set} refers to joint {slot} of a skin with {} joints",
                    joints.len()
                )
            })?;
            *total += f64::from(weight);
        }
    }
    let mut best: Option<usize> = None;
    for (j, &total) in totals.iter().enumerate() {
        if total > 0.0 && best.is_none_or(|b| total > totals[b]) {
            best = Some(j);
        }
    }
    let Some(best) = best else { return Ok(None) };
    let inverse_bind = match skin.inverse_bind_matrices() {
        Some(accessor) => {
            let m = read_floats(&accessor, data, Dimensions::Mat4)?;
            let columns = m.get(16 * best..16 * best + 16).ok_or_else(|| {
                format!(
                    "skin {}: {} inverse bind matrices for {} joints",
                    skin.index(),
                    m.len() / 16,
                    joints.len()
                )
            })?;
            Matrix4::from_column_slice(columns)
        }
        None => Matrix4::identity(),
    };
    Ok(Some(worlds.of(joints[best]) * inverse_bind))
}

/// The primitive's triangles (strips and fans converted as the glTF spec defines them), each
/// index checked against the primitive's vertex count.
fn primitive_triangles(
    primitive: &gltf::Primitive,
    vertex_count: usize,
    data: &Bytes,
) -> Fallible<Vec<[u32; 3]>> {
    let indices = match primitive.indices() {
        Some(accessor) => read_indices(&accessor, data)?,
        None => {
            let n = u32::try_from(vertex_count).map_err(|_| "too many vertices")?;
            data.budget
                .charge(vertex_count, || format!("listing {vertex_count} vertices"))?;
            (0..n).collect()
        }
    };
    if let Some(&bad) = indices.iter().find(|&&i| i as usize >= vertex_count) {
        return Err(format!("index {bad} ≥ vertex count {vertex_count}"));
    }
    let n = indices.len();
    let v = &indices;
    Ok(match primitive.mode() {
        Mode::Triangles => v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        Mode::TriangleStrip => (0..n.saturating_sub(2))
            .map(|i| [v[i], v[i + 1 + i % 2], v[i + 2 - i % 2]])
            .collect(),
        Mode::TriangleFan => (1..n.saturating_sub(1))
            .map(|i| [v[i], v[i + 1], v[0]])
            .collect(),
        _ => Vec::new(),
    })
}
