//! glTF 2.0 binary (`.glb`) writer: a mesh, its morph targets and its animations in one file
//! that any glTF viewer plays.
//!
//! # Layout
//!
//! One scene with one node holding one mesh with one triangle primitive:
//!
//! * `POSITION` (with `min`/`max`), `NORMAL` (area-weighted smooth normals of the rest shape)
//!   and `u32` indices; every vertex keeps its index, so landmark indices stay valid;
//! * one morph target per [`Mesh::morph_targets`] entry (`POSITION` offsets, with the `min`/`max`
//!   the specification requires, and `NORMAL` offsets), named in `mesh.extras.targetNames`;
//!   `mesh.weights` is all zeros, so the file shows the rest shape when no animation plays;
//! * one glTF animation per [`Animation`], each a single `weights` channel on the node.
//!
//! # Animations
//!
//! * [`AnimationData::Weights`]: the curves are matched to the mesh's morph targets by name with
//!   [`crate::names::bind_curves`] (curves that match no target are dropped; an animation none of
//!   whose curves match is an error). Keys at `frame / fps` seconds, `LINEAR` interpolation, one
//!   weight per morph target of the file per key.
//! * [`AnimationData::Shapes`], the **exact** form: every frame becomes a morph target of its own
//!   (its offsets from the rest positions), named `frame{i}` (all of one animation's frames get the
//!   suffix `.1`, `.2`, ... when a name is already taken, by a mesh target or an earlier shapes
//!   animation). The animation is a
//!   `STEP` weights animation with one key per frame: at `i / fps` seconds the weight of
//!   `frame{i}` is 1 and every other weight is 0, so sampling the file at a frame's time gives
//!   that frame's vertex positions exactly as stored (up to the `f32` rounding of
//!   `rest + (frame - rest)`), with no morph-target fitting. The cost is one morph target per
//!   frame (`12 * vertices` bytes each) plus `frames * targets` weights.
//!
//! # Normals of the morph targets
//!
//! Clients add morph-target normal offsets linearly and renormalise (three.js, game engines);
//! without them a moving face is lit with its rest normals. By default
//! ([`TargetNormals::PerTarget`]) a target's `NORMAL` offset is the smooth normal of
//! `rest + target` minus the rest normal: exact for a target played alone at weight 1 (so exact
//! for every frame of the exact form), the usual linear approximation for mixes.
//! [`TargetNormals::Given`] takes them from the caller (the compact form fits them over many
//! poses, see [`crate::output::compact`]).
//!
//! Every morph target in the file (mesh targets first, then the frame targets of each shapes
//! animation in order) gets a weight in every animation: weights animations leave frame targets
//! at 0, shapes animations leave mesh targets at 0.
//!
//! Key times are `frame / fps` seconds rounded once to `f32`; a reader that samples at
//! `frame / fps` computed the same way (as [`crate::io::gltf::load_gltf`] does) lands exactly
//! on the keys, which matters for the `STEP` keys of the exact form.
//!
//! The parts: `animations` plans and encodes the animations, `normals` makes the normals,
//! `glb` builds the binary chunk and the container.
//!
//! [`AnimationData::Weights`]: crate::AnimationData::Weights
//! [`AnimationData::Shapes`]: crate::AnimationData::Shapes

mod animations;
mod glb;
mod normals;

use std::path::Path;

use serde_json::{json, Map, Value};

use animations::{encode_animation, encode_frame_targets, plan_animations};
pub(crate) use glb::assemble;
use glb::{Builder, CONTEXT};
pub(crate) use normals::smooth_normals;
pub use normals::{normal_offsets, vertex_normals};

use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// How the `NORMAL` offsets of the mesh's own morph targets are made (frame targets of the
/// exact form always get the exact normal change of their frame).
#[derive(Debug, Clone, Copy, Default)]
pub enum TargetNormals<'a> {
    /// `normal(rest + target) - normal(rest)`, smooth area-weighted normals.
    #[default]
    PerTarget,
    /// One offset per vertex for each of the mesh's morph targets, in order.
    Given(&'a [Vec<[f32; 3]>]),
}

/// Writes `mesh` and `animations` to `path` as a binary glTF 2.0 file (see the module docs for
/// the layout), atomically: a reader never sees half a file, and on error the old file stays.
pub fn write_glb(path: &Path, mesh: &Mesh, animations: &[Animation]) -> Result<()> {
    write_glb_with(path, mesh, animations, TargetNormals::PerTarget)
}

/// [`write_glb`] with the morph targets' normal offsets chosen by `normals`.
pub fn write_glb_with(
    path: &Path,
    mesh: &Mesh,
    animations: &[Animation],
    normals: TargetNormals,
) -> Result<()> {
    let bytes = encode(mesh, animations, normals, &path.display().to_string())?;
    super::write_atomic(path, &bytes)
}

/// The bytes of the binary glTF 2.0 file [`write_glb`] writes.
pub fn glb_bytes(mesh: &Mesh, animations: &[Animation]) -> Result<Vec<u8>> {
    encode(mesh, animations, TargetNormals::PerTarget, CONTEXT)
}

/// The bytes of the file [`write_glb_with`] writes.
pub fn glb_bytes_with(
    mesh: &Mesh,
    animations: &[Animation],
    normals: TargetNormals,
) -> Result<Vec<u8>> {
    encode(mesh, animations, normals, CONTEXT)
}

/// The bytes of the file: every input is checked and planned first, then encoded in file order.
fn encode(
    mesh: &Mesh,
    animations: &[Animation],
    normals: TargetNormals,
    context: &str,
) -> Result<Vec<u8>> {
    check_mesh(mesh, normals, context)?;
    let (plans, target_names) = plan_animations(mesh, animations, context)?;
    let target_count = target_names.len();

    let mut b = Builder::default();
    let position = b.vec3(&mesh.positions, true)?;
    let rest_normals = smooth_normals(mesh);
    let normal = b.vec3(&rest_normals, false)?;
    let indices = b.indices(&mesh.triangles)?;
    let mut targets = Vec::with_capacity(target_count);
    encode_mesh_targets(&mut b, mesh, normals, &rest_normals, &mut targets)?;
    encode_frame_targets(&mut b, mesh, &plans, &rest_normals, &mut targets)?;
    let mut gltf_animations = Vec::with_capacity(plans.len());
    for (anim, plan) in animations.iter().zip(&plans) {
        gltf_animations.push(encode_animation(&mut b, mesh, anim, plan, target_count)?);
    }
    let primitive = json!({ "POSITION": position, "NORMAL": normal });
    let gltf_mesh = mesh_json(primitive, indices, targets, target_names);
    let root = document_json(gltf_mesh, gltf_animations, &mut b);
    let json = serde_json::to_vec(&root)
        .map_err(|e| Error::invalid(context, format!("cannot encode the glTF JSON: {e}")))?;
    assemble(json, b.bin, context)
}

/// Checks the mesh and the caller's normal offsets before any animation is looked at.
fn check_mesh(mesh: &Mesh, normals: TargetNormals, context: &str) -> Result<()> {
    mesh.validate(context)?;
    if let TargetNormals::Given(given) = normals {
        check_given_normals(mesh, given, context)?;
    }
    let n = mesh.vertex_count();
    if n >= u32::MAX as usize {
        return Err(Error::invalid(
            context,
            format!("{n} vertices do not fit 32-bit indices"),
        ));
    }
    Ok(())
}

/// [`TargetNormals::Given`] must hold one finite offset per vertex for each mesh target.
fn check_given_normals(mesh: &Mesh, given: &[Vec<[f32; 3]>], context: &str) -> Result<()> {
    let n = mesh.vertex_count();
    if given.len() != mesh.morph_targets.len() || given.iter().any(|g| g.len() != n) {
        return Err(Error::invalid(
            context,
            format!(
                "{} normal offset lists for {} morph targets of {n} vertices",
                given.len(),
                mesh.morph_targets.len()
            ),
        ));
    }
    if given.iter().flatten().flatten().any(|c| !c.is_finite()) {
        return Err(Error::invalid(context, "a normal offset is not finite"));
    }
    Ok(())
}

/// Appends the mesh's own morph targets, with their normal offsets chosen by `normals`.
fn encode_mesh_targets(
    b: &mut Builder,
    mesh: &Mesh,
    normals: TargetNormals,
    rest_normals: &[[f32; 3]],
    targets: &mut Vec<Value>,
) -> Result<()> {
    let mut shape = Vec::with_capacity(mesh.vertex_count());
    for (t, target) in mesh.morph_targets.iter().enumerate() {
        let accessor = b.vec3(&target.deltas, true)?;
        let normal_deltas = match normals {
            TargetNormals::Given(given) => b.vec3(&given[t], false)?,
            TargetNormals::PerTarget => {
                shape.clear();
                shape.extend(
                    mesh.positions
                        .iter()
                        .zip(&target.deltas)
                        .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]),
                );
                let moved = normal_offsets(&shape, &mesh.triangles, rest_normals);
                b.vec3(&moved, false)?
            }
        };
        targets.push(json!({ "POSITION": accessor, "NORMAL": normal_deltas }));
    }
    Ok(())
}

/// The glTF mesh: one triangle primitive with `attributes`, and the morph targets (named in
/// `extras.targetNames`, default weights 0) when there are any.
fn mesh_json(
    attributes: Value,
    indices: usize,
    targets: Vec<Value>,
    target_names: Vec<String>,
) -> Value {
    let target_count = target_names.len();
    let mut primitive = Map::new();
    primitive.insert("attributes".into(), attributes);
    primitive.insert("indices".into(), json!(indices));
    primitive.insert("mode".into(), json!(4));
    let mut gltf_mesh = Map::new();
    gltf_mesh.insert("name".into(), json!("face"));
    if target_count > 0 {
        primitive.insert("targets".into(), Value::Array(targets));
        gltf_mesh.insert("weights".into(), json!(vec![0.0f32; target_count]));
        gltf_mesh.insert("extras".into(), json!({ "targetNames": target_names }));
    }
    gltf_mesh.insert("primitives".into(), json!([Value::Object(primitive)]));
    Value::Object(gltf_mesh)
}

/// The root JSON object: one scene, one node showing `gltf_mesh`, and the builder's accessors
/// and buffer views (taken out of `b`, whose binary chunk stays for [`assemble`]).
fn document_json(gltf_mesh: Value, gltf_animations: Vec<Value>, b: &mut Builder) -> Value {
    let bin_len = b.bin.len();
    let mut root = Map::new();
    root.insert(
        "asset".into(),
        json!({ "version": "2.0", "generator": "faceret" }),
    );
    root.insert("scene".into(), json!(0));
    root.insert("scenes".into(), json!([{ "nodes": [0] }]));
    root.insert("nodes".into(), json!([{ "name": "face", "mesh": 0 }]));
    root.insert("meshes".into(), json!([gltf_mesh]));
    if !gltf_animations.is_empty() {
        root.insert("animations".into(), Value::Array(gltf_animations));
    }
    root.insert(
        "accessors".into(),
        Value::Array(std::mem::take(&mut b.accessors)),
    );
    root.insert(
        "bufferViews".into(),
        Value::Array(std::mem::take(&mut b.buffer_views)),
    );
    root.insert("buffers".into(), json!([{ "byteLength": bin_len }]));
    Value::Object(root)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::animation::AnimationData;
    use crate::mesh::MorphTarget;

    fn quad() -> Mesh {
        Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            morph_targets: vec![MorphTarget {
                name: "jawOpen".into(),
                deltas: vec![[0.0, -0.5, 0.0]; 4],
            }],
            ..Mesh::default()
        }
    }

    #[test]
    fn glb_header_and_chunks_are_aligned() {
        let bytes = glb_bytes(&quad(), &[]).unwrap();
        assert_eq!(&bytes[0..4], b"glTF");
        assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 2);
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        assert_eq!(json_len % 4, 0);
        assert_eq!(&bytes[16..20], b"JSON");
        let bin_at = 20 + json_len;
        let bin_len = u32::from_le_bytes(bytes[bin_at..bin_at + 4].try_into().unwrap()) as usize;
        assert_eq!(bin_len % 4, 0);
        assert_eq!(&bytes[bin_at + 4..bin_at + 8], b"BIN\0");
        assert_eq!(bin_at + 8 + bin_len, bytes.len());
        let json: Value = serde_json::from_slice(&bytes[20..bin_at]).unwrap();
        assert_eq!(json["asset"]["generator"], "faceret");
        assert_eq!(json["meshes"][0]["extras"]["targetNames"][0], "jawOpen");
        assert_eq!(json["meshes"][0]["weights"], json!([0.0]));
    }

    #[test]
    fn normals_are_area_weighted_and_unit() {
        let mut m = quad();
        m.positions.push([5.0, 5.0, 5.0]); // unused vertex
        let n = smooth_normals(&m);
        for v in &n[..4] {
            assert_eq!(*v, [0.0, 0.0, 1.0]);
        }
        assert_eq!(n[4], [0.0, 0.0, 1.0]);
        // A bent pair: the big triangle dominates the shared vertices.
        let bent = Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [10.0, 0.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            triangles: vec![[0, 2, 1], [0, 1, 3]],
            ..Mesh::default()
        };
        let n = smooth_normals(&bent);
        assert!(n[0][2] > 0.99 && n[0][0] > 0.0, "{:?}", n[0]);
        for v in n {
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let m = quad();
        let anim = |fps: f32, data: AnimationData| Animation {
            name: "a".into(),
            fps,
            data,
        };
        let w = |values: Vec<f32>| AnimationData::Weights {
            names: vec!["jawOpen".into()],
            values,
        };
        for bad in [
            anim(0.0, w(vec![0.0])),
            anim(f32::NAN, w(vec![0.0])),
            anim(30.0, w(vec![])),
            anim(30.0, w(vec![f32::INFINITY])),
            anim(
                30.0,
                AnimationData::Weights {
                    names: vec!["Foo".into()],
                    values: vec![1.0],
                },
            ),
            anim(
                30.0,
                AnimationData::Shapes {
                    vertex_count: 3,
                    positions: vec![[0.0; 3]; 3],
                },
            ),
            anim(
                30.0,
                AnimationData::Shapes {
                    vertex_count: 4,
                    positions: vec![[0.0; 3]; 6],
                },
            ),
            anim(
                30.0,
                AnimationData::Shapes {
                    vertex_count: 4,
                    positions: vec![[f32::NAN; 3]; 4],
                },
            ),
        ] {
            let e = glb_bytes(&m, std::slice::from_ref(&bad));
            assert!(
                matches!(e, Err(Error::Invalid { .. } | Error::VertexCount { .. })),
                "{bad:?}: {e:?}"
            );
        }
        // Key times past f32 range; a frame whose offset from the rest shape overflows.
        let e = glb_bytes(&m, &[anim(1e-45, w(vec![0.0, 0.0]))]);
        assert!(matches!(e, Err(Error::Invalid { .. })), "{e:?}");
        let mut far = quad();
        far.positions[0][0] = -3e38;
        let mut frame = far.positions.clone();
        frame[0][0] = 3e38;
        let e = glb_bytes(
            &far,
            &[anim(
                30.0,
                AnimationData::Shapes {
                    vertex_count: 4,
                    positions: frame,
                },
            )],
        );
        assert!(matches!(e, Err(Error::Invalid { .. })), "{e:?}");

        let mut broken = quad();
        broken.triangles.push([0, 1, 9]);
        assert!(glb_bytes(&broken, &[]).is_err());
    }

    #[test]
    fn frame_target_names_stay_unique() {
        let mut m = quad();
        m.morph_targets[0].name = "frame0".into();
        let shapes = Animation {
            name: "s".into(),
            fps: 30.0,
            data: AnimationData::Shapes {
                vertex_count: 4,
                positions: vec![[0.0; 3]; 8],
            },
        };
        let bytes = glb_bytes(&m, &[shapes.clone(), shapes]).unwrap();
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let json: Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
        assert_eq!(
            json["meshes"][0]["extras"]["targetNames"],
            json!(["frame0", "frame0.1", "frame1.1", "frame0.2", "frame1.2"])
        );
    }
}
