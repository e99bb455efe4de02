//! The 88 landmarks of the paper: the 68 ibug/Multi-PIE points from a landmark file, plus 20
//! more derived from them and the surface by fixed geometric rules (unless the file gives them).
//!
//! The rules are mirrored exactly in `python/faceret_train/core/landmarks.py`; test vectors in
//! `tests/vectors/` prove both sides pick the same vertices.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Points in the ibug/Multi-PIE scheme.
pub const IBUG_COUNT: usize = 68;
/// Points derived on top of the 68.
pub const EXTRA_COUNT: usize = 20;
/// All landmarks the pooling uses.
pub const LANDMARK_COUNT: usize = IBUG_COUNT + EXTRA_COUNT;
/// The only scheme name a landmark file may carry today.
pub const SCHEME_IBUG68: &str = "ibug68";

/// A derived landmark: the target point `Σ weight · position(ibug index)` (terms summed in
/// order, in f64), snapped to the nearest vertex not already a landmark.
#[derive(Debug, Clone, Copy)]
pub struct ExtraRule {
    pub name: &'static str,
    pub terms: &'static [(usize, f64)],
}

/// The 20 extra landmarks, in order (landmark 68 + i). "right" is the subject's right (ibug
/// points 0..8, 17..21, 36..41 side). Brow middle M = (p21 + p22) / 2; "up" = M − p8 (chin).
pub const EXTRA_RULES: [ExtraRule; EXTRA_COUNT] = [
    // M + 0.3·up
    rule("forehead_centre", &[(21, 0.65), (22, 0.65), (8, -0.3)]),
    // brow top + 0.3·up
    rule(
        "forehead_right",
        &[(19, 1.0), (21, 0.15), (22, 0.15), (8, -0.3)],
    ),
    rule(
        "forehead_left",
        &[(24, 1.0), (21, 0.15), (22, 0.15), (8, -0.3)],
    ),
    // beyond the outer brow end along the brow, a little up
    rule(
        "temple_right",
        &[(17, 1.25), (21, -0.2), (22, 0.05), (8, -0.1)],
    ),
    rule(
        "temple_left",
        &[(26, 1.25), (22, -0.2), (21, 0.05), (8, -0.1)],
    ),
    rule("glabella", &[(21, 0.4), (22, 0.4), (27, 0.2)]),
    // between the jaw line at eye height and the outer eye corner
    rule("cheekbone_right", &[(1, 0.5), (36, 0.5)]),
    rule("cheekbone_left", &[(15, 0.5), (45, 0.5)]),
    rule("cheek_right", &[(2, 0.5), (31, 0.25), (48, 0.25)]),
    rule("cheek_left", &[(14, 0.5), (35, 0.25), (54, 0.25)]),
    // below the lower lid, away from the upper lid
    rule("under_eye_right", &[(41, 1.6), (37, -0.6)]),
    rule("under_eye_left", &[(46, 1.6), (44, -0.6)]),
    // beyond the nostril, away from the nose tip
    rule("nose_side_right", &[(31, 1.5), (33, -0.5)]),
    rule("nose_side_left", &[(35, 1.5), (33, -0.5)]),
    rule("nasolabial_right", &[(31, 0.5), (48, 0.5)]),
    rule("nasolabial_left", &[(35, 0.5), (54, 0.5)]),
    rule("philtrum", &[(33, 0.5), (51, 0.5)]),
    rule("jowl_right", &[(4, 0.5), (48, 0.5)]),
    rule("jowl_left", &[(12, 0.5), (54, 0.5)]),
    rule("chin", &[(8, 0.5), (57, 0.5)]),
];

const fn rule(name: &'static str, terms: &'static [(usize, f64)]) -> ExtraRule {
    ExtraRule { name, terms }
}

/// A landmark file: `{"scheme": "ibug68", "indices": [68 vertex indices], "extra": [20]?}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarkFile {
    pub scheme: String,
    pub indices: Vec<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extra: Option<Vec<i64>>,
}

impl LandmarkFile {
    pub fn new(indices: Vec<u32>, extra: Option<Vec<u32>>) -> Self {
        LandmarkFile {
            scheme: SCHEME_IBUG68.to_string(),
            indices: indices.into_iter().map(i64::from).collect(),
            extra: extra.map(|e| e.into_iter().map(i64::from).collect()),
        }
    }

    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::files::read_regular_text(path, crate::files::MAX_JSON_BYTES)?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let not_landmarks =
            |e: serde_json::Error| Error::format(path, format!("not a landmark file: {e}"));
        let value: serde_json::Value = serde_json::from_str(text).map_err(not_landmarks)?;
        // serde would take a list as the fields in order; the format is an object
        if !value.is_object() {
            return Err(Error::format(
                path,
                "not a landmark file: the top level is not an object",
            ));
        }
        let file: LandmarkFile = serde_json::from_value(value).map_err(not_landmarks)?;
        if file.scheme != SCHEME_IBUG68 {
            return Err(Error::format(
                path,
                format!("unknown scheme '{}' (expected 'ibug68')", file.scheme),
            ));
        }
        Ok(file)
    }

    /// Writes the file atomically (temporary file, then rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::format(path, format!("cannot encode landmarks: {e}")))?;
        crate::io::write_atomic(path, text.as_bytes())
    }

    /// All 88 landmark vertex indices for a mesh with these `positions`: the file's 68, then
    /// its `extra` 20 or, without them, the derived ones. `context` names the file in errors.
    pub fn landmarks88(&self, positions: &[[f32; 3]], context: &str) -> Result<Vec<u32>> {
        let base = checked_indices(
            &self.indices,
            IBUG_COUNT,
            "indices",
            positions.len(),
            context,
        )?;
        let extra = match &self.extra {
            Some(e) => checked_indices(e, EXTRA_COUNT, "extra", positions.len(), context)?,
            None => derive_extra(positions, &base).map_err(|e| retag(e, context))?,
        };
        let all: Vec<u32> = base.into_iter().chain(extra).collect();
        check_distinct(&all, context)?;
        Ok(all)
    }
}

fn retag(e: Error, context: &str) -> Error {
    e.in_context(context)
}

fn checked_indices(
    raw: &[i64],
    expected: usize,
    field: &str,
    vertex_count: usize,
    context: &str,
) -> Result<Vec<u32>> {
    if raw.len() != expected {
        return Err(Error::invalid(
            context,
            format!("'{field}' has {} landmarks, expected {expected}", raw.len()),
        ));
    }
    raw.iter()
        .enumerate()
        .map(|(i, &v)| {
            if v < 0 || v as u64 >= vertex_count as u64 {
                Err(Error::invalid(
                    context,
                    format!(
                        "'{field}'[{i}] = {v} is not a vertex of the mesh ({vertex_count} vertices)"
                    ),
                ))
            } else {
                Ok(v as u32)
            }
        })
        .collect()
}

fn check_distinct(all: &[u32], context: &str) -> Result<()> {
    for (i, a) in all.iter().enumerate() {
        if let Some(j) = all[..i].iter().position(|b| b == a) {
            return Err(Error::invalid(
                context,
                format!("landmarks {j} and {i} are the same vertex {a}"),
            ));
        }
    }
    Ok(())
}

/// The 20 extra landmarks for a mesh, from its 68 ibug landmark vertices.
pub fn derive_extra(positions: &[[f32; 3]], ibug: &[u32]) -> Result<Vec<u32>> {
    if ibug.len() != IBUG_COUNT {
        return Err(Error::invalid(
            "landmarks",
            format!("{} ibug landmarks, expected {IBUG_COUNT}", ibug.len()),
        ));
    }
    if let Some(&bad) = ibug.iter().find(|&&i| i as usize >= positions.len()) {
        return Err(Error::invalid(
            "landmarks",
            format!(
                "vertex {bad} is past the mesh ({} vertices)",
                positions.len()
            ),
        ));
    }
    let mut taken: Vec<u32> = ibug.to_vec();
    let mut extra = Vec::with_capacity(EXTRA_COUNT);
    for rule in &EXTRA_RULES {
        let target = rule_target(positions, ibug, rule);
        let v = nearest_free_vertex(positions, target, &taken).ok_or_else(|| {
            Error::invalid(
                "landmarks",
                format!("no free vertex left for landmark '{}'", rule.name),
            )
        })?;
        taken.push(v);
        extra.push(v);
    }
    Ok(extra)
}

/// The rule's target point, summed term by term in f64 (the order is part of the contract).
pub fn rule_target(positions: &[[f32; 3]], ibug: &[u32], rule: &ExtraRule) -> [f64; 3] {
    let mut acc = [0.0f64; 3];
    for &(landmark, weight) in rule.terms {
        let p = positions[ibug[landmark] as usize];
        for c in 0..3 {
            acc[c] += weight * f64::from(p[c]);
        }
    }
    acc
}

/// Squared distance in f64, summed x, y, z in that order (shared with the Python side).
#[inline]
pub fn squared_distance(p: [f32; 3], q: [f64; 3]) -> f64 {
    let dx = f64::from(p[0]) - q[0];
    let dy = f64::from(p[1]) - q[1];
    let dz = f64::from(p[2]) - q[2];
    dx * dx + dy * dy + dz * dz
}

fn nearest_free_vertex(positions: &[[f32; 3]], target: [f64; 3], taken: &[u32]) -> Option<u32> {
    let mut best: Option<(f64, u32)> = None;
    for (v, &p) in positions.iter().enumerate() {
        let d = squared_distance(p, target);
        if best.is_none_or(|(bd, _)| d < bd) && !taken.contains(&(v as u32)) {
            best = Some((d, v as u32));
        }
    }
    best.map(|(_, v)| v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Vec<[f32; 3]> {
        (0..n * n)
            .map(|i| [(i % n) as f32, (i / n) as f32, 0.0])
            .collect()
    }

    #[test]
    fn wrong_count_and_out_of_range_are_named() {
        let pos = grid(20);
        let file = LandmarkFile::new((0..67).collect(), None);
        let err = file.landmarks88(&pos, "lm.json").unwrap_err().to_string();
        assert!(err.contains("lm.json") && err.contains("67"), "{err}");
        let mut idx: Vec<u32> = (0..68).collect();
        idx[5] = 400;
        let err = LandmarkFile::new(idx, None)
            .landmarks88(&pos, "lm.json")
            .unwrap_err()
            .to_string();
        assert!(err.contains("400") && err.contains("400 vertices"), "{err}");
    }

    #[test]
    fn derived_landmarks_are_distinct_and_free() {
        let pos = grid(30);
        let base: Vec<u32> = (0..68).map(|i| (i * 13) as u32).collect();
        let extra = derive_extra(&pos, &base).unwrap();
        assert_eq!(extra.len(), EXTRA_COUNT);
        let mut all = base.clone();
        all.extend(&extra);
        check_distinct(&all, "test").unwrap();
    }

    #[test]
    fn bad_scheme_is_rejected() {
        let err = LandmarkFile::parse(r#"{"scheme":"dlib5","indices":[]}"#, Path::new("x.json"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("x.json") && err.contains("dlib5"), "{err}");
    }
}
