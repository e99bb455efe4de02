//! Blendshape name matching across conventions: ARKit (`EyeBlinkLeft`), ICT-FaceKit
//! (`eyeBlink_L`) and camel case (`eyeBlinkLeft`) all mean the same shape, and so do FBX
//! blend-shape channels under their deformer's or namespace's name (`blendShape1.jawOpen` as
//! Maya writes them, `shapes.jawOpen`, `head:jawOpen`).

use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// A convention-free key: a trailing `_L`/`_R` (or `.L`, `-L`, ` L`) becomes `left`/`right`,
/// a prefix up to the last `.`, `:` or `|` before it (a deformer, namespace or node path) is
/// dropped, then everything is lower-cased and all but letters and digits dropped.
pub fn canonical_name(name: &str) -> String {
    let trimmed = name.trim();
    let mut base = trimmed;
    let mut side = "";
    let bytes = trimmed.as_bytes();
    if bytes.len() >= 2 && matches!(bytes[bytes.len() - 2], b'_' | b'.' | b'-' | b' ') {
        match bytes[bytes.len() - 1] {
            b'L' | b'l' => side = "left",
            b'R' | b'r' => side = "right",
            _ => {}
        }
        if !side.is_empty() {
            base = &trimmed[..trimmed.len() - 2];
        }
    }
    if let Some(i) = base.rfind(['.', ':', '|']) {
        if i + 1 < base.len() {
            base = &base[i + 1..];
        }
    }
    base.chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .flat_map(|c| c.to_lowercase())
        .chain(side.chars())
        .collect()
}

/// Which rig morph targets each animation curve drives.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveBinding {
    /// Number of morph targets on the rig.
    pub target_count: usize,
    /// `(curve index, morph target index)`; one curve may drive two targets (ARKit
    /// `BrowInnerUp` drives ICT `browInnerUp_L` and `browInnerUp_R`).
    pub pairs: Vec<(usize, usize)>,
    /// Curves that found no morph target (for example ARKit `TongueOut` on an ICT rig).
    pub unmatched: Vec<String>,
}

impl CurveBinding {
    /// Rig weights (one per morph target) from one frame of curve values.
    pub fn rig_weights(&self, curve_values: &[f32]) -> Vec<f32> {
        let mut weights = Vec::new();
        self.rig_weights_into(curve_values, &mut weights);
        weights
    }

    /// [`CurveBinding::rig_weights`] into a buffer the caller keeps (no allocation once it
    /// has grown to the rig's target count).
    pub fn rig_weights_into(&self, curve_values: &[f32], weights: &mut Vec<f32>) {
        weights.clear();
        weights.resize(self.target_count, 0.0);
        for &(c, t) in &self.pairs {
            if let Some(&v) = curve_values.get(c) {
                weights[t] = v;
            }
        }
    }
}

/// Matches curve names to the rig's morph targets: exact name first, then the canonical key,
/// then a split shape (`X` drives `X_L` and `X_R` when the rig has no `X`).
/// Fails when no curve drives any morph target: that animation is for another rig.
pub fn bind_curves(curve_names: &[String], rig: &Mesh) -> Result<CurveBinding> {
    let keys: Vec<String> = rig
        .morph_targets
        .iter()
        .map(|t| canonical_name(&t.name))
        .collect();
    let mut pairs = Vec::new();
    let mut unmatched = Vec::new();
    for (c, name) in curve_names.iter().enumerate() {
        let found = match rig.morph_target_index(name) {
            Some(t) => vec![t],
            None => {
                let key = canonical_name(name);
                match keys.iter().position(|k| *k == key) {
                    Some(t) => vec![t],
                    None => [format!("{key}left"), format!("{key}right")]
                        .iter()
                        .filter_map(|k| keys.iter().position(|x| x == k))
                        .collect(),
                }
            }
        };
        if found.is_empty() {
            unmatched.push(name.clone());
        }
        pairs.extend(found.into_iter().map(|t| (c, t)));
    }
    if pairs.is_empty() && !curve_names.is_empty() {
        return Err(Error::invalid(
            "animation curves",
            format!(
                "none of the {} curves ({}...) matches a morph target of the mesh ({} targets)",
                curve_names.len(),
                curve_names[0],
                rig.morph_targets.len()
            ),
        ));
    }
    Ok(CurveBinding {
        target_count: rig.morph_targets.len(),
        pairs,
        unmatched,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conventions_meet_in_one_key() {
        for n in ["EyeBlinkLeft", "eyeBlink_L", "eyeBlinkLeft", "eye_blink.L"] {
            assert_eq!(canonical_name(n), "eyeblinkleft", "{n}");
        }
        assert_eq!(canonical_name("jawLeft"), "jawleft");
        assert_eq!(canonical_name("mouthSmile_R"), "mouthsmileright");
        for n in [
            "blendShape1.jawOpen",
            "shapes.jawOpen",
            "head:JawOpen",
            "a|b|jaw_open",
        ] {
            assert_eq!(canonical_name(n), "jawopen", "{n}");
        }
        assert_eq!(canonical_name("blendShape1.eyeBlink_L"), "eyeblinkleft");
        assert_eq!(canonical_name("shapes."), "shapes");
    }

    fn rig(names: &[&str]) -> Mesh {
        Mesh {
            positions: vec![[0.0; 3]],
            morph_targets: names
                .iter()
                .map(|n| crate::mesh::MorphTarget {
                    name: n.to_string(),
                    deltas: vec![[0.0; 3]],
                })
                .collect(),
            ..Mesh::default()
        }
    }

    #[test]
    fn split_shapes_are_driven_by_one_curve() {
        let r = rig(&["browInnerUp_L", "browInnerUp_R", "jawOpen"]);
        let curves = vec![
            "BrowInnerUp".to_string(),
            "JawOpen".into(),
            "TongueOut".into(),
        ];
        let b = bind_curves(&curves, &r).unwrap();
        assert_eq!(b.pairs, vec![(0, 0), (0, 1), (1, 2)]);
        assert_eq!(b.unmatched, vec!["TongueOut".to_string()]);
        assert_eq!(b.rig_weights(&[0.5, 0.25, 1.0]), vec![0.5, 0.5, 0.25]);
    }

    /// Live Link Face's `JawOpen` drives an FBX head's `blendShape1.jawOpen`; another mesh's
    /// `blendShape2.jawOpen` is the same shape.
    #[test]
    fn deformer_prefixes_bind() {
        let r = rig(&["blendShape1.jawOpen", "shapes.eyeBlink_L"]);
        let curves = vec!["JawOpen".to_string(), "EyeBlinkLeft".into()];
        let b = bind_curves(&curves, &r).unwrap();
        assert_eq!(b.pairs, vec![(0, 0), (1, 1)]);
        assert_eq!(
            canonical_name("blendShape2.jawOpen"),
            canonical_name("blendShape1.jawOpen")
        );
    }

    #[test]
    fn foreign_curves_are_an_error() {
        let r = rig(&["jawOpen"]);
        assert!(bind_curves(&["Foo".to_string()], &r).is_err());
    }
}
