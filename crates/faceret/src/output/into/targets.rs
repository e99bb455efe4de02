//! New morph targets on the face mesh ([`super::IntoForm::Targets`]): B's offsets carried by
//! the similarity into each primitive's own data space (zero on primitives that are not B),
//! named after the face's own targets.

use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Map, Value};

use super::face::{FaceMesh, PrimitiveSpan};
use super::writer::Writer;
use crate::error::Result;
use crate::mesh::MorphTarget;
use crate::output::similarity::Similarity;

/// Appends `targets` (B space) to every primitive of the face mesh, in each primitive's own
/// data space (see the module docs).
pub(super) fn add_targets(
    w: &mut Writer,
    face: &FaceMesh,
    targets: &[MorphTarget],
    normal_offsets: &[Vec<[f32; 3]>],
) -> Result<()> {
    let m = face.mesh;
    for p in 0..face.primitive_count {
        let new = primitive_targets(w, face, p, targets, normal_offsets)?;
        let prim = &mut w.json["meshes"][m]["primitives"][p];
        match prim.get_mut("targets") {
            Some(Value::Array(list)) => list.extend(new),
            _ => {
                prim["targets"] = Value::Array(new);
            }
        }
    }
    let names = new_target_names(face, targets);
    name_targets(&mut w.json["meshes"][m], names, face, targets.len());
    Ok(())
}

/// The new targets of primitive `p`: carried into its data space where the primitive is part
/// of B, zero accessors where it is not.
fn primitive_targets(
    w: &mut Writer,
    face: &FaceMesh,
    p: usize,
    targets: &[MorphTarget],
    normal_offsets: &[Vec<[f32; 3]>],
) -> Result<Vec<Value>> {
    let span = face.spans.iter().find(|sp| sp.primitive == p);
    let prim = &w.json["meshes"][face.mesh]["primitives"][p];
    let has_normals = prim["attributes"].get("NORMAL").is_some();
    let count = prim["attributes"]
        .get("POSITION")
        .and_then(Value::as_u64)
        .and_then(|a| w.json["accessors"].get(a as usize))
        .and_then(|a| a.get("count"))
        .and_then(Value::as_u64)
        .unwrap_or(0) as usize;
    let mut new = Vec::with_capacity(targets.len());
    for (t, target) in targets.iter().enumerate() {
        let entry = match span {
            Some(sp) => {
                let s = &face.fit.similarity;
                let normals = has_normals.then(|| normal_offsets[t].as_slice());
                span_target(w, s, sp, &target.deltas, normals)?
            }
            None => {
                let mut entry = Map::new();
                entry.insert("POSITION".into(), json!(w.zeros(count, true)));
                if has_normals {
                    entry.insert("NORMAL".into(), json!(w.zeros(count, false)));
                }
                entry
            }
        };
        new.push(Value::Object(entry));
    }
    Ok(new)
}

/// One new target of a primitive that is part of B: B's offsets (and normal offsets, when the
/// primitive has normals) carried by the similarity and into the primitive's data space.
fn span_target(
    w: &mut Writer,
    s: &Similarity,
    sp: &PrimitiveSpan,
    deltas: &[[f32; 3]],
    normal_offsets: Option<&[[f32; 3]]>,
) -> Result<Map<String, Value>> {
    let mut d = vec![[0.0f32; 3]; sp.vertex_count];
    let mut n = vec![
        [0.0f32; 3];
        if normal_offsets.is_some() {
            sp.vertex_count
        } else {
            0
        }
    ];
    for (j, &local) in sp.local_vertices.iter().enumerate() {
        let b = sp.first_vertex + j;
        d[local as usize] = apply(&sp.to_local, s.offset(deltas[b]));
        if let Some(normals) = normal_offsets {
            let placed = s.normal_offset(normals[b]);
            n[local as usize] = apply(&sp.normal_to_local, placed);
        }
    }
    let mut entry = Map::new();
    entry.insert("POSITION".into(), json!(w.vec3(&d, true)?));
    if normal_offsets.is_some() {
        entry.insert("NORMAL".into(), json!(w.vec3(&n, false)?));
    }
    Ok(entry)
}

/// The face's target names followed by the new targets' names, each new one given the first
/// suffix `.1`, `.2`, ... that makes it unique.
fn new_target_names(face: &FaceMesh, targets: &[MorphTarget]) -> Vec<String> {
    let mut names: Vec<String> = face
        .placed
        .morph_targets
        .iter()
        .map(|t| t.name.clone())
        .collect();
    let mut taken: std::collections::HashSet<String> = names.iter().cloned().collect();
    for t in targets {
        let mut name = t.name.clone();
        let mut k = 1;
        while taken.contains(&name) {
            name = format!("{}.{k}", t.name);
            k += 1;
        }
        taken.insert(name.clone());
        names.push(name);
    }
    names
}

/// Gives the face mesh's JSON default weights for its `added` new targets and `names` in
/// `extras.targetNames`.
fn name_targets(mesh: &mut Value, names: Vec<String>, face: &FaceMesh, added: usize) {
    let existing = face.placed.morph_targets.len();
    let mut defaults: Vec<Value> = match mesh.get("weights") {
        Some(Value::Array(a)) => a.clone(),
        _ => vec![json!(0.0); existing],
    };
    defaults.extend(std::iter::repeat_n(json!(0.0), added));
    mesh["weights"] = Value::Array(defaults);
    match mesh.get_mut("extras") {
        None | Some(Value::Null) => mesh["extras"] = json!({ "targetNames": names }),
        Some(Value::Object(extras)) => {
            extras.insert("targetNames".into(), json!(names));
        }
        Some(_) => {} // extras of another kind: left as they are (targets stay unnamed)
    }
}

/// `m · d` in f32.
fn apply(m: &Matrix3<f64>, d: [f32; 3]) -> [f32; 3] {
    let q = m * Vector3::new(f64::from(d[0]), f64::from(d[1]), f64::from(d[2]));
    [q.x as f32, q.y as f32, q.z as f32]
}
