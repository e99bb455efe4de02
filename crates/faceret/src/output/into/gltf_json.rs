//! The glTF JSON as [`serde_json::Value`]s, read and appended to: what every part of the
//! rewrite needs of it.

use serde_json::{json, Value};

/// Appends `value` to the array `key` of `json` (created when missing); returns its index.
pub(super) fn push(json: &mut Value, key: &str, value: Value) -> usize {
    if !json.get(key).is_some_and(Value::is_array) {
        json[key] = json!([]);
    }
    let list = json[key].as_array_mut().expect("just made an array");
    list.push(value);
    list.len() - 1
}

pub(super) fn array<'v>(json: &'v Value, key: &str) -> &'v [Value] {
    json.get(key)
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or(&[])
}

pub(super) fn mesh_name(mesh: &Value, index: usize) -> String {
    mesh.get("name")
        .and_then(Value::as_str)
        .map(str::to_string)
        .unwrap_or_else(|| format!("mesh{index}"))
}

/// A mesh's morph target names (`extras.targetNames`, else `target{i}`, made unique as
/// [`crate::io::gltf`] does).
pub(super) fn target_names(mesh: &Value, prims: &[Value]) -> Vec<String> {
    let count = prims
        .iter()
        .map(|p| array(p, "targets").len())
        .max()
        .unwrap_or(0);
    let given = mesh
        .get("extras")
        .and_then(|e| e.get("targetNames"))
        .and_then(Value::as_array);
    let mut names: Vec<String> = Vec::with_capacity(count);
    for i in 0..count {
        let name = given
            .and_then(|g| g.get(i))
            .and_then(Value::as_str)
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .unwrap_or_else(|| format!("target{i}"));
        let name = if names.contains(&name) {
            format!("{name}#{i}")
        } else {
            name
        };
        names.push(name);
    }
    names
}
