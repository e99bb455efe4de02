//! glTF 2.0 (`.gltf` with `.bin` files or data URIs, and `.glb`) → one [`Mesh`] with morph
//! targets, plus morph-weight [`Animation`]s.
//!
//! The `gltf` crate parses the JSON; `gltf_data.rs` loads the buffers (safely: see there)
//! and decodes `EXT_meshopt_compression`; we read the accessors ourselves. `KHR_mesh_quantization`
//! needs nothing more: its attributes are integer accessors, decoded as the spec says, and the
//! node transforms glTF-Transform or gltfpack add put them back in place. Extensions about looks
//! (texture formats such as `EXT_texture_webp`, materials, lights, VRM data) are ignored even
//! where required; Draco and `KHR_meshopt_compression` geometry is refused by name.
//!
//! The `gltf` crate's reader asserts on accessor layouts it does not expect (a `VEC2` position,
//! a float index buffer, a count of zero) and its validation indexes accessors before checking
//! them, so a malformed file could panic. Here every layout, count and byte range is checked
//! first, every decoded value is counted against the file's budget, and a bad file is an
//! [`Error`] naming it.

use std::collections::HashMap;
use std::path::Path;

use gltf::accessor::sparse::IndexType;
use gltf::accessor::{DataType, Dimensions};
use gltf::animation::{Interpolation, Property};
use gltf::mesh::Mode;
use gltf::{Accessor, Document, Semantic};
use nalgebra::{Matrix3, Matrix4, Vector3};

use super::gltf_data::{Bytes, Fallible};
pub use super::gltf_data::{BUDGET_FLOOR_VALUES, BUDGET_VALUES_PER_BYTE};
use crate::animation::{Animation, AnimationData};
use crate::error::{Error, Result};
use crate::io::Scene;
use crate::mesh::{GltfSource, Mesh, MorphTarget, Part};

/// Largest accessor we allocate for without a buffer to back it (a sparse accessor with no
/// buffer view can claim any count).
const MAX_UNBACKED_ELEMENTS: usize = 1 << 26;
/// Largest sampled animation, in weights (frames × curves).
const MAX_SAMPLED_VALUES: f64 = (1u64 << 28) as f64;

/// Required extensions that change geometry and that faceret cannot decode, with what to do.
const UNSUPPORTED_GEOMETRY: &[(&str, &str)] = &[
    (
        "KHR_draco_mesh_compression",
        "Draco-compressed geometry is not supported: re-encode the file with meshopt \
         (`npx @gltf-transform/cli meshopt in.glb out.glb`), which faceret reads",
    ),
    (
        "KHR_meshopt_compression",
        "KHR_meshopt_compression is not supported yet (EXT_meshopt_compression is)",
    ),
];

/// Loads the default scene (or the first, or every root node when the file has no scene).
///
/// Every node with a mesh contributes its triangle primitives (`TRIANGLES`, and strips and
/// fans converted; points and lines are skipped), positions placed by the node's world
/// transform (a skinned mesh: by its bind pose, see [`GltfSource::transform`]; skinning itself
/// is not evaluated), one [`Part`] per primitive named `meshName#primitiveIndex` with its
/// [`GltfSource`]. Morph targets keep position deltas only (turned by the same transform's
/// linear part), are named by `mesh.extras.targetNames` (else `target{i}`) and are merged by
/// name across meshes, zero where a primitive lacks one.
///
/// Each glTF animation with morph `weights` channels becomes one [`Animation`] sampled at
/// `fps` from t = 0 to its last key; translation, rotation and scale channels are ignored
/// (faceret retargets deformation, not rigid head motion).
pub fn load_gltf(path: &Path, fps: f32) -> Result<Scene> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::invalid(
            path.display().to_string(),
            format!("the sampling rate must be positive, not {fps}"),
        ));
    }
    let bytes = read_regular_file(path)?;
    let (document, data) = open(&bytes, path).map_err(|m| Error::format(path, m))?;
    drop(bytes);
    let mesh = build_mesh(&document, &data).map_err(|m| Error::format(path, m))?;
    mesh.validate(&path.display().to_string())?;
    let animations = document
        .animations()
        .map(|a| load_animation(&a, &data, fps))
        .filter_map(|a| a.transpose())
        .collect::<Fallible<Vec<_>>>()
        .map_err(|m| Error::format(path, m))?;
    Ok(Scene {
        mesh: Some(mesh),
        animations,
    })
}

/// The values of the accessors `indices` of the glTF file at `path`, each flattened to
/// `count × components` floats, read as [`load_gltf`] reads geometry (meshopt views decoded,
/// normalised integers mapped, sparse values applied, every range checked): for rewriting
/// parts of a file ([`crate::output::into`] extends the avatar's own weight animations).
pub(crate) fn accessor_floats(path: &Path, indices: &[usize]) -> Result<Vec<Vec<f32>>> {
    let bytes = read_regular_file(path)?;
    let (document, data) = open(&bytes, path).map_err(|m| Error::format(path, m))?;
    indices
        .iter()
        .map(|&i| {
            let accessor = document
                .accessors()
                .nth(i)
                .ok_or_else(|| format!("accessor {i} does not exist"))?;
            let (kind, normalized) = (accessor.data_type(), accessor.normalized());
            read_components(&accessor, &data, |b| decode_float(kind, normalized, b))
        })
        .collect::<Fallible<Vec<_>>>()
        .map_err(|m| Error::format(path, m))
}

/// A FIFO or device named `x.glb` would block or never end.
fn read_regular_file(path: &Path) -> Result<Vec<u8>> {
    crate::files::read_regular(path, crate::files::MAX_FILE_BYTES)
}

// ---------------------------------------------------------------------------------------------
// Document and buffers
// ---------------------------------------------------------------------------------------------

fn open(bytes: &[u8], path: &Path) -> Fallible<(Document, Bytes)> {
    check_glb_header(bytes)?;
    let gltf::Gltf { document, blob } =
        gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| e.to_string())?;
    check_position_indices(document.as_json())?;
    validate(document.as_json())?;
    check_required_extensions(document.as_json())?;
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let data = Bytes::load(&document, blob, folder, bytes.len() as u64)?;
    Ok((document, data))
}

/// The `gltf` crate subtracts 12 from the GLB header's length without checking it.
fn check_glb_header(bytes: &[u8]) -> Fallible<()> {
    if !bytes.starts_with(b"glTF") {
        return Ok(());
    }
    let length = bytes
        .get(8..12)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
    match length {
        Some(n) if (12..=bytes.len()).contains(&n) => Ok(()),
        _ => Err("the GLB header is truncated or its length is wrong".into()),
    }
}

/// The `gltf` crate's validation looks up each primitive's POSITION accessor before it checks
/// that the index exists.
fn check_position_indices(root: &gltf::json::Root) -> Fallible<()> {
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let key = gltf::json::validation::Checked::Valid(Semantic::Positions);
            if let Some(index) = primitive.attributes.get(&key) {
                if index.value() >= accessors {
                    return Err(format!(
                        "meshes[{m}].primitives[{p}] POSITION refers to accessor {} of {accessors}",
                        index.value()
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Top-level arrays faceret never reads: problems inside them (a WebP texture without a
/// fallback `source`, a material extension) must not block the geometry.
const UNREAD: &[&str] = &["textures", "images", "samplers", "materials", "cameras"];

/// Problems named in an "invalid glTF" error before the rest are only counted: a file with a
/// problem in each of its hundreds of accessors still gets a line one can read.
const PROBLEMS_SHOWN: usize = 3;

/// The glTF spec's checks, plus the channel targets the `gltf` crate forgets to check (it
/// unwraps them later), less four: POSITION `min`/`max` are required but unused here, and
/// some exporters omit them; an accessor without `bufferView` (glTF 2.0 allows it: its
/// elements are zeros, and sparse values go over those; the crate refuses it, gltf-rs issue
/// 346, and Ready Player Me writes its eyes' morph targets so); problems inside the [`UNREAD`]
/// arrays (references to them from meshes are still checked: a primitive's material is looked
/// up); and the crate's list of the extensions it implements, which says nothing about what
/// faceret needs (see [`check_required_extensions`]).
fn validate(root: &gltf::json::Root) -> Fallible<()> {
    use gltf::json::validation::{Error as Problem, Validate};
    use gltf::json::Path as JsonPath;
    let mut errors = Vec::new();
    let mut report = |path: &dyn Fn() -> JsonPath, error: Problem| {
        let path = path().to_string();
        let bounds =
            path.contains("[\"POSITION\"]") && (path.ends_with(".min") || path.ends_with(".max"));
        let zeros = is_accessor_field(&path, "bufferView") && error == Problem::Missing;
        let extension = path.starts_with("extensionsRequired") && error == Problem::Unsupported;
        let unread = UNREAD.iter().any(|top| {
            path.strip_prefix(top)
                .is_some_and(|rest| rest.starts_with('['))
        });
        if !(extension || unread || zeros || bounds && error == Problem::Missing) {
            errors.push(format!("{path}: {error}"));
        }
    };
    root.validate(root, JsonPath::new, &mut report);
    for (a, animation) in root.animations.iter().enumerate() {
        for (c, channel) in animation.channels.iter().enumerate() {
            let path = || {
                JsonPath::new()
                    .field("animations")
                    .index(a)
                    .field("channels")
                    .index(c)
                    .field("target")
            };
            channel.target.validate(root, path, &mut report);
        }
    }
    match errors.len() {
        0 => Ok(()),
        n if n <= PROBLEMS_SHOWN => Err(format!("invalid glTF: {}", errors.join("; "))),
        n => Err(format!(
            "invalid glTF: {}; and {} more problems",
            errors[..PROBLEMS_SHOWN].join("; "),
            n - PROBLEMS_SHOWN
        )),
    }
}

/// `accessors[N].FIELD`: a field of an accessor itself (not of its `sparse` object).
fn is_accessor_field(path: &str, field: &str) -> bool {
    path.strip_prefix("accessors[")
        .and_then(|rest| rest.split_once("]."))
        .is_some_and(|(index, rest)| index.bytes().all(|b| b.is_ascii_digit()) && rest == field)
}

fn check_required_extensions(root: &gltf::json::Root) -> Fallible<()> {
    for required in &root.extensions_required {
        if let Some((_, why)) = UNSUPPORTED_GEOMETRY.iter().find(|(n, _)| n == required) {
            return Err(format!("requires {required}: {why}"));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Accessors
// ---------------------------------------------------------------------------------------------

/// An accessor's elements flattened (`count × components`), every byte range checked and the
/// values charged to the budget before they are allocated.
fn read_components<T: Copy + Default>(
    accessor: &Accessor,
    data: &Bytes,
    decode: impl Fn(&[u8]) -> T,
) -> Fallible<Vec<T>> {
    let name = format!("accessor {}", accessor.index());
    let components = accessor.dimensions().multiplicity();
    let component_size = accessor.data_type().size();
    let element_size = components * component_size;
    let count = accessor.count();
    if count == 0 {
        return Err(format!("{name} has no elements"));
    }
    let values = count.saturating_mul(components);
    let mut out = Vec::new();
    match accessor.view() {
        Some(view) => {
            let bytes = data.view(&view).ok_or_else(|| {
                format!("{name}: buffer view {} is outside its buffer", view.index())
            })?;
            let stride = view.stride().unwrap_or(element_size);
            if stride < element_size {
                return Err(format!(
                    "{name}: stride {stride} < element size {element_size}"
                ));
            }
            let needed = (count - 1)
                .checked_mul(stride)
                .and_then(|n| n.checked_add(element_size))
                .and_then(|n| n.checked_add(accessor.offset()));
            if needed.is_none_or(|n| n > bytes.len()) {
                return Err(format!(
                    "{name}: {count} elements overrun buffer view {}",
                    view.index()
                ));
            }
            data.budget
                .charge(values, || format!("reading {name} ({count} elements)"))?;
            out.reserve(values);
            for i in 0..count {
                let start = accessor.offset() + i * stride;
                let element = bytes.get(start..start + element_size).unwrap_or_default();
                out.extend(element.chunks_exact(component_size).map(&decode));
            }
        }
        None => {
            if count > MAX_UNBACKED_ELEMENTS {
                return Err(format!("{name}: {count} elements without a buffer view"));
            }
            data.budget
                .charge(values, || format!("reading {name} ({count} elements)"))?;
            out.resize(values, T::default());
        }
    }
    if let Some(sparse) = accessor.sparse() {
        apply_sparse(
            &name,
            &sparse,
            data,
            components,
            component_size,
            &mut out,
            &decode,
        )?;
    }
    Ok(out)
}

fn apply_sparse<T>(
    name: &str,
    sparse: &gltf::accessor::sparse::Sparse,
    data: &Bytes,
    components: usize,
    component_size: usize,
    out: &mut [T],
    decode: &impl Fn(&[u8]) -> T,
) -> Fallible<()> {
    let n = sparse.count();
    let index_size = match sparse.indices().index_type() {
        IndexType::U8 => 1,
        IndexType::U16 => 2,
        IndexType::U32 => 4,
    };
    let element_size = components * component_size;
    let range = |view: gltf::buffer::View, offset: usize, size: usize| {
        let end = n.checked_mul(size)?.checked_add(offset)?;
        data.view(&view)?.get(offset..end)
    };
    let indices = range(
        sparse.indices().view(),
        sparse.indices().offset(),
        index_size,
    );
    let values = range(
        sparse.values().view(),
        sparse.values().offset(),
        element_size,
    );
    let (Some(indices), Some(values)) = (indices, values) else {
        return Err(format!(
            "{name}: sparse indices or values overrun their buffer views"
        ));
    };
    let elements = out.len() / components.max(1);
    for (index, value) in indices
        .chunks_exact(index_size)
        .zip(values.chunks_exact(element_size))
    {
        let i = decode_unsigned(index) as usize;
        if i >= elements {
            return Err(format!("{name}: sparse index {i} ≥ count {elements}"));
        }
        for (slot, c) in out[i * components..(i + 1) * components]
            .iter_mut()
            .zip(value.chunks_exact(component_size))
        {
            *slot = decode(c);
        }
    }
    Ok(())
}

/// Little-endian unsigned integer of 1, 2 or 4 bytes.
fn decode_unsigned(bytes: &[u8]) -> u32 {
    bytes
        .iter()
        .rev()
        .fold(0u32, |acc, &b| (acc << 8) | u32::from(b))
}

/// One component as a float, normalised integers mapped as the glTF spec says.
fn decode_float(data_type: DataType, normalized: bool, b: &[u8]) -> f32 {
    let u = decode_unsigned(b);
    match (data_type, normalized) {
        (DataType::F32, _) => f32::from_bits(u),
        (DataType::I8, true) => (f32::from(u as u8 as i8) / 127.0).max(-1.0),
        (DataType::U8, true) => u as f32 / 255.0,
        (DataType::I16, true) => (f32::from(u as u16 as i16) / 32767.0).max(-1.0),
        (DataType::U16, true) => u as f32 / 65535.0,
        (DataType::I8, false) => f32::from(u as u8 as i8),
        (DataType::I16, false) => f32::from(u as u16 as i16),
        (_, _) => u as f32,
    }
}

fn read_floats(accessor: &Accessor, data: &Bytes, dimensions: Dimensions) -> Fallible<Vec<f32>> {
    if accessor.dimensions() != dimensions {
        return Err(format!(
            "accessor {} is {:?}, expected {dimensions:?}",
            accessor.index(),
            accessor.dimensions()
        ));
    }
    let (data_type, normalized) = (accessor.data_type(), accessor.normalized());
    if data_type == DataType::U32 && normalized {
        return Err(format!("accessor {} is a normalised u32", accessor.index()));
    }
    read_components(accessor, data, |b| decode_float(data_type, normalized, b))
}

fn read_vec3(accessor: &Accessor, data: &Bytes) -> Fallible<Vec<[f32; 3]>> {
    let flat = read_floats(accessor, data, Dimensions::Vec3)?;
    Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn read_indices(accessor: &Accessor, data: &Bytes) -> Fallible<Vec<u32>> {
    let integer = matches!(
        accessor.data_type(),
        DataType::U8 | DataType::U16 | DataType::U32
    );
    if accessor.dimensions() != Dimensions::Scalar || !integer {
        return Err(format!(
            "index accessor {} must hold unsigned integer scalars",
            accessor.index()
        ));
    }
    read_components(accessor, data, decode_unsigned)
}

// ---------------------------------------------------------------------------------------------
// Mesh
// ---------------------------------------------------------------------------------------------

fn build_mesh(document: &Document, data: &Bytes) -> Fallible<Mesh> {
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
fn target_names(mesh: &gltf::Mesh) -> Vec<String> {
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

// ---------------------------------------------------------------------------------------------
// Animation
// ---------------------------------------------------------------------------------------------

/// One `weights` channel, read and checked.
struct WeightChannel {
    interpolation: Interpolation,
    times: Vec<f32>,
    /// Per key: `targets` values (LINEAR, STEP) or in-tangents, values, out-tangents
    /// (CUBICSPLINE), each `targets` long.
    values: Vec<f32>,
    /// The animation curve each of the mesh's targets writes to.
    columns: Vec<usize>,
}

fn load_animation(
    animation: &gltf::Animation,
    data: &Bytes,
    fps: f32,
) -> Fallible<Option<Animation>> {
    let name = animation
        .name()
        .map(str::to_string)
        .unwrap_or_else(|| format!("animation{}", animation.index()));
    let mut curves: Vec<String> = Vec::new();
    let mut columns_by_name: HashMap<String, usize> = HashMap::new();
    let mut channels = Vec::new();
    for channel in animation.channels() {
        if channel.target().property() != Property::MorphTargetWeights {
            continue;
        }
        let Some(mesh) = channel.target().node().mesh() else {
            continue;
        };
        let names = target_names(&mesh);
        data.budget.charge(names.len(), || {
            format!("animation '{name}' channel {}", channel.index())
        })?;
        let columns = names
            .into_iter()
            .map(|n| curve_column(&mut curves, &mut columns_by_name, n))
            .collect();
        let read = read_channel(&channel, columns, data)
            .map_err(|m| format!("animation '{name}' channel {}: {m}", channel.index()))?;
        channels.push(read);
    }
    if channels.is_empty() || curves.is_empty() {
        return Ok(None);
    }
    let values = sample_channels(&channels, curves.len(), fps, data)
        .map_err(|m| format!("animation '{name}': {m}"))?;
    Ok(Some(Animation {
        name,
        fps,
        data: AnimationData::Weights {
            names: curves,
            values,
        },
    }))
}

fn curve_column(
    curves: &mut Vec<String>,
    columns: &mut HashMap<String, usize>,
    name: String,
) -> usize {
    *columns.entry(name).or_insert_with_key(|name| {
        curves.push(name.clone());
        curves.len() - 1
    })
}

fn read_channel(
    channel: &gltf::animation::Channel,
    columns: Vec<usize>,
    data: &Bytes,
) -> Fallible<WeightChannel> {
    let sampler = channel.sampler();
    let times = read_floats(&sampler.input(), data, Dimensions::Scalar)?;
    if times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| w[1] < w[0]) {
        return Err("key times must be finite and increasing".into());
    }
    let values = read_floats(&sampler.output(), data, Dimensions::Scalar)?;
    let interpolation = sampler.interpolation();
    let per_key = match interpolation {
        Interpolation::CubicSpline => 3 * columns.len(),
        _ => columns.len(),
    };
    if values.len() != times.len() * per_key {
        return Err(format!(
            "{} outputs for {} keys of {} morph targets ({interpolation:?})",
            values.len(),
            times.len(),
            columns.len()
        ));
    }
    Ok(WeightChannel {
        interpolation,
        times,
        values,
        columns,
    })
}

/// Frame-major weights of all channels at `frame / fps`, frames `0 ..= floor(duration·fps)`.
/// Where two channels drive the same curve name, the later channel wins.
/// Every sampled value (each channel's columns at each frame) is charged to the budget.
fn sample_channels(
    channels: &[WeightChannel],
    curves: usize,
    fps: f32,
    data: &Bytes,
) -> Fallible<Vec<f32>> {
    let duration = channels
        .iter()
        .filter_map(|c| c.times.last().copied())
        .fold(0.0f32, f32::max);
    let frames_f = (f64::from(duration) * f64::from(fps) + 1e-4).floor() + 1.0;
    if frames_f * curves as f64 > MAX_SAMPLED_VALUES {
        return Err(format!("{duration} s at {fps} fps is too long to sample"));
    }
    let frames = frames_f as usize;
    let sampled: usize = channels.iter().map(|c| c.columns.len()).sum();
    data.budget.charge(
        frames.saturating_mul(curves.saturating_add(sampled)),
        || format!("sampling {frames} frames of {curves} curves"),
    )?;
    let mut values = vec![0.0f32; frames * curves];
    let mut scratch = Vec::new();
    for channel in channels {
        scratch.resize(channel.columns.len(), 0.0);
        for (f, row) in values.chunks_exact_mut(curves).enumerate() {
            let t = (f as f64 / f64::from(fps)) as f32;
            sample(channel, t, &mut scratch);
            for (&column, &v) in channel.columns.iter().zip(&scratch) {
                row[column] = v;
            }
        }
    }
    Ok(values)
}

/// The channel's values at time `t` (held constant before the first and after the last key).
fn sample(channel: &WeightChannel, t: f32, out: &mut [f32]) {
    let k = out.len();
    let times = &channel.times;
    let cubic = channel.interpolation == Interpolation::CubicSpline;
    let value = |key: usize, j: usize| {
        if cubic {
            channel.values[(3 * key + 1) * k + j]
        } else {
            channel.values[key * k + j]
        }
    };
    let last = times.len() - 1;
    let i = times.partition_point(|&x| x <= t);
    if i == 0 || i > last {
        let key = if i == 0 { 0 } else { last };
        for (j, o) in out.iter_mut().enumerate() {
            *o = value(key, j);
        }
        return;
    }
    let (i0, i1) = (i - 1, i);
    let dt = times[i1] - times[i0];
    let s = (t - times[i0]) / dt;
    for (j, o) in out.iter_mut().enumerate() {
        let (p0, p1) = (value(i0, j), value(i1, j));
        *o = match channel.interpolation {
            Interpolation::Step => p0,
            Interpolation::Linear => p0 + s * (p1 - p0),
            Interpolation::CubicSpline => {
                let m0 = dt * channel.values[(3 * i0 + 2) * k + j];
                let m1 = dt * channel.values[(3 * i1) * k + j];
                hermite(p0, m0, p1, m1, s)
            }
        };
    }
}

/// Cubic Hermite spline between `p0` and `p1` with tangents `m0`, `m1` (already scaled by the
/// key interval), at `s` ∈ [0, 1].
fn hermite(p0: f32, m0: f32, p1: f32, m1: f32, s: f32) -> f32 {
    let s2 = s * s;
    let s3 = s2 * s;
    (2.0 * s3 - 3.0 * s2 + 1.0) * p0
        + (s3 - 2.0 * s2 + s) * m0
        + (-2.0 * s3 + 3.0 * s2) * p1
        + (s3 - s2) * m1
}

#[cfg(test)]
mod tests {
    //! Helpers only; whole files are built and loaded in `tests/io_gltf.rs`.
    use super::*;

    #[test]
    fn hermite_meets_its_end_points_and_tangents() {
        assert_eq!(hermite(1.0, 5.0, 3.0, -7.0, 0.0), 1.0);
        assert_eq!(hermite(1.0, 5.0, 3.0, -7.0, 1.0), 3.0);
        // Zero tangents: smoothstep between the values.
        assert_eq!(hermite(0.0, 0.0, 1.0, 0.0, 0.5), 0.5);
        // Tangents of the straight line reproduce it.
        assert!((hermite(0.0, 2.0, 2.0, 2.0, 0.25) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn normalised_integers_follow_the_spec() {
        assert_eq!(decode_float(DataType::U8, true, &[255]), 1.0);
        assert_eq!(decode_float(DataType::I8, true, &[0x80]), -1.0);
        assert_eq!(decode_float(DataType::I16, true, &[0xff, 0x7f]), 1.0);
        assert_eq!(decode_float(DataType::U16, false, &[0x34, 0x12]), 4660.0);
        assert_eq!(
            decode_float(DataType::F32, false, &1.5f32.to_le_bytes()),
            1.5
        );
        assert_eq!(decode_unsigned(&[1, 2, 3, 4]), 0x0403_0201);
    }

    #[test]
    fn percent_decoding_and_glb_headers() {
        use super::super::gltf_data::percent_decode;
        assert_eq!(percent_decode("a%20b%zz%4"), b"a b%zz%4");
        assert_eq!(percent_decode("%+1"), b"%+1");
        assert!(check_glb_header(b"{}").is_ok());
        assert!(check_glb_header(b"glTF\x02\0\0\0\x0c\0\0\0").is_ok());
        assert!(check_glb_header(b"glTF\x02\0\0\0\x0b\0\0\0").is_err());
        assert!(check_glb_header(b"glTF\x02\0").is_err());
    }
}
