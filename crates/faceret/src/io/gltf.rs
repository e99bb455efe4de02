//! glTF 2.0 (`.gltf` with `.bin` files or data URIs, and `.glb`) → one [`Mesh`] with morph
//! targets, plus morph-weight [`Animation`]s.
//!
//! The `gltf` crate parses the JSON and loads the buffers; we read the accessors ourselves.
//! Its reader asserts on accessor layouts it does not expect (a `VEC2` position, a float index
//! buffer, a count of zero) and its validation indexes accessors before checking them, so a
//! malformed file could panic. Here every layout, count and byte range is checked first and a
//! bad file is an [`Error`] naming it.

use std::collections::HashMap;
use std::path::Path;

use gltf::accessor::sparse::IndexType;
use gltf::accessor::{DataType, Dimensions};
use gltf::animation::{Interpolation, Property};
use gltf::mesh::Mode;
use gltf::{Accessor, Document, Semantic};
use nalgebra::{Matrix3, Matrix4, Vector3};

use crate::animation::{Animation, AnimationData};
use crate::error::{Error, Result};
use crate::io::Scene;
use crate::mesh::{Mesh, MorphTarget, Part};

/// Problems found below the file level; [`load_gltf`] adds the path.
type Fallible<T> = std::result::Result<T, String>;

/// Largest accessor we allocate for without a buffer to back it (a sparse accessor with no
/// buffer view can claim any count).
const MAX_UNBACKED_ELEMENTS: usize = 1 << 26;
/// Largest sampled animation, in weights (frames × curves).
const MAX_SAMPLED_VALUES: f64 = (1u64 << 28) as f64;

/// Loads the default scene (or the first, or every root node when the file has no scene).
///
/// Every node with a mesh contributes its triangle primitives (`TRIANGLES`, and strips and
/// fans converted; points and lines are skipped), positions in world space, one [`Part`] per
/// primitive named `meshName#primitiveIndex`. Morph targets keep position deltas only (turned
/// by the node's linear transform), are named by `mesh.extras.targetNames` (else `target{i}`)
/// and are merged by name across meshes, zero where a primitive lacks one.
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
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let (document, buffers) = open(&bytes, path).map_err(|m| Error::format(path, m))?;
    let mesh = build_mesh(&document, &buffers).map_err(|m| Error::format(path, m))?;
    mesh.validate(&path.display().to_string())?;
    let animations = document
        .animations()
        .map(|a| load_animation(&a, &buffers, fps))
        .filter_map(|a| a.transpose())
        .collect::<Fallible<Vec<_>>>()
        .map_err(|m| Error::format(path, m))?;
    Ok(Scene {
        mesh: Some(mesh),
        animations,
    })
}

// ---------------------------------------------------------------------------------------------
// Document and buffers
// ---------------------------------------------------------------------------------------------

fn open(bytes: &[u8], path: &Path) -> Fallible<(Document, Vec<gltf::buffer::Data>)> {
    check_glb_header(bytes)?;
    let gltf = gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| e.to_string())?;
    check_position_indices(gltf.document.as_json())?;
    validate(gltf.document.as_json())?;
    check_buffer_uris(&gltf.document)?;
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let buffers = gltf::import_buffers(&gltf.document, Some(base), gltf.blob)
        .map_err(|e| format!("cannot load buffers: {e}"))?;
    Ok((gltf.document, buffers))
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

/// The glTF spec's checks, plus the channel targets the `gltf` crate forgets to check (it
/// unwraps them later), less one: POSITION `min`/`max` are required but unused here, and some
/// exporters omit them.
fn validate(root: &gltf::json::Root) -> Fallible<()> {
    use gltf::json::validation::{Error as Problem, Validate};
    use gltf::json::Path as JsonPath;
    let mut errors = Vec::new();
    let mut report = |path: &dyn Fn() -> JsonPath, error: Problem| {
        let path = path().to_string();
        let bounds =
            path.contains("[\"POSITION\"]") && (path.ends_with(".min") || path.ends_with(".max"));
        if !(bounds && error == Problem::Missing) {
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
    if errors.is_empty() {
        Ok(())
    } else {
        Err(format!("invalid glTF: {}", errors.join("; ")))
    }
}

/// The `gltf` crate unwraps the percent-decoding of relative URIs; reject what would fail.
fn check_buffer_uris(document: &Document) -> Fallible<()> {
    for buffer in document.buffers() {
        if let gltf::buffer::Source::Uri(uri) = buffer.source() {
            if !uri.contains(':') && String::from_utf8(percent_decode(uri)).is_err() {
                return Err(format!(
                    "buffer {}: URI '{uri}' is not valid UTF-8",
                    buffer.index()
                ));
            }
        }
    }
    Ok(())
}

fn percent_decode(text: &str) -> Vec<u8> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes
            .get(i + 1..i + 3)
            .filter(|h| h.iter().all(u8::is_ascii_hexdigit))
            .and_then(|h| std::str::from_utf8(h).ok())
            .and_then(|h| u8::from_str_radix(h, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(b)) => {
                out.push(b);
                i += 3;
            }
            (b, _) => {
                out.push(b);
                i += 1;
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Accessors
// ---------------------------------------------------------------------------------------------

/// An accessor's elements flattened (`count × components`), every byte range checked.
fn read_components<T: Copy + Default>(
    accessor: &Accessor,
    buffers: &[gltf::buffer::Data],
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
    let mut out = Vec::new();
    match accessor.view() {
        Some(view) => {
            let bytes = view_bytes(&view, buffers).ok_or_else(|| {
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
            out.reserve(count * components);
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
            out.resize(count * components, T::default());
        }
    }
    if let Some(sparse) = accessor.sparse() {
        apply_sparse(
            &name,
            &sparse,
            buffers,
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
    buffers: &[gltf::buffer::Data],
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
        view_bytes(&view, buffers)?.get(offset..end)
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

fn view_bytes<'b>(
    view: &gltf::buffer::View,
    buffers: &'b [gltf::buffer::Data],
) -> Option<&'b [u8]> {
    let end = view.offset().checked_add(view.length())?;
    buffers.get(view.buffer().index())?.get(view.offset()..end)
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

fn read_floats(
    accessor: &Accessor,
    buffers: &[gltf::buffer::Data],
    dimensions: Dimensions,
) -> Fallible<Vec<f32>> {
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
    read_components(accessor, buffers, |b| {
        decode_float(data_type, normalized, b)
    })
}

fn read_vec3(accessor: &Accessor, buffers: &[gltf::buffer::Data]) -> Fallible<Vec<[f32; 3]>> {
    let flat = read_floats(accessor, buffers, Dimensions::Vec3)?;
    Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn read_indices(accessor: &Accessor, buffers: &[gltf::buffer::Data]) -> Fallible<Vec<u32>> {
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
    read_components(accessor, buffers, decode_unsigned)
}

// ---------------------------------------------------------------------------------------------
// Mesh
// ---------------------------------------------------------------------------------------------

fn build_mesh(document: &Document, buffers: &[gltf::buffer::Data]) -> Fallible<Mesh> {
    let mut builder = MeshBuilder::default();
    for (node, world) in scene_nodes(document) {
        let Some(mesh) = node.mesh() else { continue };
        let names = target_names(&mesh);
        for primitive in mesh.primitives() {
            builder
                .add_primitive(&mesh, &primitive, &world, &names, buffers)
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

/// Every node of the scene with its world transform, parents first. Iterative, and each node
/// is visited once, so a deep or cyclic (invalid) hierarchy cannot overflow the stack.
fn scene_nodes(document: &Document) -> Vec<(gltf::Node<'_>, Matrix4<f32>)> {
    let roots: Vec<gltf::Node> = match document
        .default_scene()
        .or_else(|| document.scenes().next())
    {
        Some(scene) => scene.nodes().collect(),
        None => {
            let mut is_child = vec![false; document.nodes().len()];
            for child in document.nodes().flat_map(|n| n.children()) {
                is_child[child.index()] = true;
            }
            document.nodes().filter(|n| !is_child[n.index()]).collect()
        }
    };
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
        let world = parent * Matrix4::from(node.transform().matrix());
        let children: Vec<_> = node.children().collect();
        stack.extend(children.into_iter().rev().map(|c| (c, world)));
        out.push((node, world));
    }
    out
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
    for i in 0..count {
        let given = extras.get(i).cloned().flatten();
        let name = given.unwrap_or_else(|| format!("target{i}"));
        let name = if names.contains(&name) {
            format!("{name}#{i}")
        } else {
            name
        };
        names.push(name);
    }
    names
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
        mesh: &gltf::Mesh,
        primitive: &gltf::Primitive,
        world: &Matrix4<f32>,
        names: &[String],
        buffers: &[gltf::buffer::Data],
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
        let positions = read_vec3(&position_accessor, buffers)?;
        let triangles = primitive_triangles(primitive, positions.len(), buffers)?;
        if triangles.is_empty() {
            return Ok(());
        }
        let base = self.mesh.positions.len();
        let offset = u32::try_from(base + positions.len())
            .map(|_| base as u32)
            .map_err(|_| "more than 2^32 vertices in all")?;
        self.add_morph_targets(primitive, positions.len(), world, names, buffers)?;
        let linear = linear_part(world);
        let translation = Vector3::new(world[(0, 3)], world[(1, 3)], world[(2, 3)]);
        self.mesh.positions.extend(positions.iter().map(|p| {
            let q = linear * Vector3::from(*p) + translation;
            [q.x, q.y, q.z]
        }));
        self.mesh.parts.push(Part {
            name: format!("{}#{}", mesh_name(mesh), primitive.index()),
            material: primitive.material().name().map(str::to_string),
            first_triangle: self.mesh.triangles.len(),
            triangle_count: triangles.len(),
        });
        self.mesh
            .triangles
            .extend(triangles.into_iter().map(|t| t.map(|i| i + offset)));
        Ok(())
    }

    /// Position deltas of each target, written at this primitive's vertex range
    /// `self.mesh.positions.len() ..` (before the positions themselves are appended).
    fn add_morph_targets(
        &mut self,
        primitive: &gltf::Primitive,
        vertex_count: usize,
        world: &Matrix4<f32>,
        names: &[String],
        buffers: &[gltf::buffer::Data],
    ) -> Fallible<()> {
        let base = self.mesh.positions.len();
        let linear = linear_part(world);
        for (i, target) in primitive.morph_targets().enumerate() {
            let Some(accessor) = target.positions() else {
                continue;
            };
            let deltas = read_vec3(&accessor, buffers)?;
            if deltas.len() != vertex_count {
                return Err(format!(
                    "morph target {i} has {} offsets for {vertex_count} vertices",
                    deltas.len()
                ));
            }
            let name = names
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("target{i}"));
            let t = self.target(name);
            let out = &mut self.mesh.morph_targets[t].deltas;
            out.resize(base, [0.0; 3]);
            out.extend(deltas.iter().map(|d| {
                let q = linear * Vector3::from(*d);
                [q.x, q.y, q.z]
            }));
        }
        Ok(())
    }

    fn target(&mut self, name: String) -> usize {
        if let Some(&t) = self.targets.get(&name) {
            return t;
        }
        let t = self.mesh.morph_targets.len();
        self.mesh.morph_targets.push(MorphTarget {
            name: name.clone(),
            deltas: Vec::new(),
        });
        self.targets.insert(name, t);
        t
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

/// The primitive's triangles (strips and fans converted as the glTF spec defines them), each
/// index checked against the primitive's vertex count.
fn primitive_triangles(
    primitive: &gltf::Primitive,
    vertex_count: usize,
    buffers: &[gltf::buffer::Data],
) -> Fallible<Vec<[u32; 3]>> {
    let indices = match primitive.indices() {
        Some(accessor) => read_indices(&accessor, buffers)?,
        None => {
            let n = u32::try_from(vertex_count).map_err(|_| "too many vertices")?;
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
    buffers: &[gltf::buffer::Data],
    fps: f32,
) -> Fallible<Option<Animation>> {
    let name = animation
        .name()
        .map(str::to_string)
        .unwrap_or_else(|| format!("animation{}", animation.index()));
    let mut curves: Vec<String> = Vec::new();
    let mut channels = Vec::new();
    for channel in animation.channels() {
        if channel.target().property() != Property::MorphTargetWeights {
            continue;
        }
        let Some(mesh) = channel.target().node().mesh() else {
            continue;
        };
        let columns = target_names(&mesh)
            .into_iter()
            .map(|n| curve_column(&mut curves, n))
            .collect();
        let read = read_channel(&channel, columns, buffers)
            .map_err(|m| format!("animation '{name}' channel {}: {m}", channel.index()))?;
        channels.push(read);
    }
    if channels.is_empty() || curves.is_empty() {
        return Ok(None);
    }
    let values = sample_channels(&channels, curves.len(), fps)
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

fn curve_column(curves: &mut Vec<String>, name: String) -> usize {
    match curves.iter().position(|c| *c == name) {
        Some(i) => i,
        None => {
            curves.push(name);
            curves.len() - 1
        }
    }
}

fn read_channel(
    channel: &gltf::animation::Channel,
    columns: Vec<usize>,
    buffers: &[gltf::buffer::Data],
) -> Fallible<WeightChannel> {
    let sampler = channel.sampler();
    let times = read_floats(&sampler.input(), buffers, Dimensions::Scalar)?;
    if times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| w[1] < w[0]) {
        return Err("key times must be finite and increasing".into());
    }
    let values = read_floats(&sampler.output(), buffers, Dimensions::Scalar)?;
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
fn sample_channels(channels: &[WeightChannel], curves: usize, fps: f32) -> Fallible<Vec<f32>> {
    let duration = channels
        .iter()
        .filter_map(|c| c.times.last().copied())
        .fold(0.0f32, f32::max);
    let frames_f = (f64::from(duration) * f64::from(fps) + 1e-4).floor() + 1.0;
    if frames_f * curves as f64 > MAX_SAMPLED_VALUES {
        return Err(format!("{duration} s at {fps} fps is too long to sample"));
    }
    let frames = frames_f as usize;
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
        assert_eq!(percent_decode("a%20b%zz%4"), b"a b%zz%4");
        assert_eq!(percent_decode("%+1"), b"%+1");
        assert!(check_glb_header(b"{}").is_ok());
        assert!(check_glb_header(b"glTF\x02\0\0\0\x0c\0\0\0").is_ok());
        assert!(check_glb_header(b"glTF\x02\0\0\0\x0b\0\0\0").is_err());
        assert!(check_glb_header(b"glTF\x02\0").is_err());
    }
}
