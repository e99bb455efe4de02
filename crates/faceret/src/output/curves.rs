//! Weight curves in and out: the Live Link Face CSV a rig fit writes (`--curves-out`), and the
//! report of which input curves drove which morph targets (`--curves`).
//!
//! # The CSV
//!
//! The layout of Epic's Live Link Face app: `Timecode,BlendShapeCount`, the 52 ARKit
//! blendshapes in the app's order, then the head and eye rotations (written as 0). A target of
//! B whose name means an ARKit blendshape ([`crate::names::canonical_name`]: `eyeBlink_L`,
//! `eyeBlinkLeft` and `EyeBlinkLeft` are one) fills that column; ARKit columns B has no target
//! for are 0; B's other targets follow the ARKit columns under their own names (before the
//! rotations), so nothing solved is lost and faceret reads the file back onto B by name.
//! Timecodes count frames on the app's 60-frame base from 00:00:00:00.000.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::names::{canonical_name, CurveBinding};

/// The 52 ARKit blendshapes in Live Link Face's column order.
pub const ARKIT_BLENDSHAPES: [&str; 52] = [
    "EyeBlinkLeft",
    "EyeLookDownLeft",
    "EyeLookInLeft",
    "EyeLookOutLeft",
    "EyeLookUpLeft",
    "EyeSquintLeft",
    "EyeWideLeft",
    "EyeBlinkRight",
    "EyeLookDownRight",
    "EyeLookInRight",
    "EyeLookOutRight",
    "EyeLookUpRight",
    "EyeSquintRight",
    "EyeWideRight",
    "JawForward",
    "JawRight",
    "JawLeft",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthRight",
    "MouthLeft",
    "MouthSmileLeft",
    "MouthSmileRight",
    "MouthFrownLeft",
    "MouthFrownRight",
    "MouthDimpleLeft",
    "MouthDimpleRight",
    "MouthStretchLeft",
    "MouthStretchRight",
    "MouthRollLower",
    "MouthRollUpper",
    "MouthShrugLower",
    "MouthShrugUpper",
    "MouthPressLeft",
    "MouthPressRight",
    "MouthLowerDownLeft",
    "MouthLowerDownRight",
    "MouthUpperUpLeft",
    "MouthUpperUpRight",
    "BrowDownLeft",
    "BrowDownRight",
    "BrowInnerUp",
    "BrowOuterUpLeft",
    "BrowOuterUpRight",
    "CheekPuff",
    "CheekSquintLeft",
    "CheekSquintRight",
    "NoseSneerLeft",
    "NoseSneerRight",
    "TongueOut",
];

/// The head and eye rotation columns that end a Live Link Face row.
const ROTATIONS: [&str; 9] = [
    "HeadYaw",
    "HeadPitch",
    "HeadRoll",
    "LeftEyeYaw",
    "LeftEyePitch",
    "LeftEyeRoll",
    "RightEyeYaw",
    "RightEyePitch",
    "RightEyeRoll",
];

/// The ARKit blendshape a morph target name means, if any.
pub fn arkit_name(target: &str) -> Option<&'static str> {
    let key = canonical_name(target);
    ARKIT_BLENDSHAPES
        .iter()
        .copied()
        .find(|a| canonical_name(a) == key)
}

/// The CSV text of `weights` (`frames × names.len()`) at `fps`.
pub fn livelink_csv(names: &[String], weights: &[f32], fps: f32) -> Result<String> {
    let m = names.len();
    if m == 0 || weights.is_empty() || weights.len() % m != 0 {
        return Err(Error::invalid(
            "Live Link Face CSV",
            format!(
                "{} weights are not whole frames of {m} curves",
                weights.len()
            ),
        ));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::invalid(
            "Live Link Face CSV",
            format!("the frame rate must be positive, not {fps}"),
        ));
    }
    // Column sources: an ARKit column takes the first target that means it.
    let mut arkit_source = [None; 52];
    let mut extra = Vec::new();
    for (t, name) in names.iter().enumerate() {
        match arkit_name(name).and_then(|a| ARKIT_BLENDSHAPES.iter().position(|x| *x == a)) {
            Some(c) if arkit_source[c].is_none() => arkit_source[c] = Some(t),
            _ => extra.push(t),
        }
    }
    let columns = 52 + extra.len() + ROTATIONS.len();
    let mut out = String::from("Timecode,BlendShapeCount");
    for a in ARKIT_BLENDSHAPES {
        out.push(',');
        out.push_str(a);
    }
    for &t in &extra {
        out.push(',');
        out.push_str(&names[t].replace([',', '\n', '\r'], "_"));
    }
    for r in ROTATIONS {
        out.push(',');
        out.push_str(r);
    }
    out.push('\n');
    for (f, row) in weights.chunks_exact(m).enumerate() {
        out.push_str(&timecode(f, fps));
        let _ = write!(out, ",{columns}");
        for source in arkit_source {
            let w = source.map_or(0.0, |t| row[t]);
            let _ = write!(out, ",{w:.6}");
        }
        for &t in &extra {
            let _ = write!(out, ",{:.6}", row[t]);
        }
        for _ in ROTATIONS {
            out.push_str(",0");
        }
        out.push('\n');
    }
    Ok(out)
}

/// Writes [`livelink_csv`] to `path` atomically.
pub fn write_livelink_csv(path: &Path, names: &[String], weights: &[f32], fps: f32) -> Result<()> {
    let text = livelink_csv(names, weights, fps).map_err(|e| match e {
        Error::Invalid { message, .. } => Error::format(path, message),
        other => other,
    })?;
    crate::io::write_atomic(path, text.as_bytes())
}

/// `HH:MM:SS:FF.fff` of frame `f` at `fps` on the 60-frame base.
fn timecode(f: usize, fps: f32) -> String {
    let seconds = f as f64 / f64::from(fps);
    let whole = seconds.floor();
    let frame = (seconds - whole) * 60.0;
    let s = whole as u64;
    format!(
        "{:02}:{:02}:{:02}:{frame:06.3}",
        s / 3600,
        (s / 60) % 60,
        s % 60
    )
}

/// Which curves of an animation bound to which morph targets of a rig.
#[derive(Debug, Clone, PartialEq)]
pub struct BindingReport {
    /// (curve, the targets it drives).
    pub bound: Vec<(String, Vec<String>)>,
    /// Curves that drive nothing.
    pub unbound: Vec<String>,
    /// Morph targets no curve drives.
    pub undriven: Vec<String>,
}

impl BindingReport {
    pub fn new(curves: &[String], binding: &CurveBinding, rig: &Mesh) -> BindingReport {
        let mut bound: Vec<(String, Vec<String>)> = Vec::new();
        let mut driven = vec![false; rig.morph_targets.len()];
        // each curve's targets in one pass over the pairs (not a pass per curve: 10⁵ curves
        // took quadratic time)
        let mut per_curve: Vec<Vec<usize>> = vec![Vec::new(); curves.len()];
        for &(c, t) in &binding.pairs {
            if let Some(list) = per_curve.get_mut(c) {
                list.push(t);
            }
        }
        for (name, targets) in curves.iter().zip(per_curve) {
            let targets: Vec<String> = targets
                .into_iter()
                .filter_map(|t| {
                    let target = rig.morph_targets.get(t)?;
                    driven[t] = true;
                    Some(target.name.clone())
                })
                .collect();
            if !targets.is_empty() {
                bound.push((name.clone(), targets));
            }
        }
        let undriven = rig
            .morph_targets
            .iter()
            .zip(&driven)
            .filter(|(_, &d)| !d)
            .map(|(t, _)| t.name.clone())
            .collect();
        BindingReport {
            bound,
            unbound: binding.unmatched.clone(),
            undriven,
        }
    }

    /// Lines for a user: the count, each binding, the unbound curves and undriven targets.
    pub fn lines(&self) -> Vec<String> {
        let total = self.bound.len() + self.unbound.len();
        let mut lines = vec![format!(
            "curves: {} of {total} drive the rig's morph targets",
            self.bound.len()
        )];
        let pairs: Vec<String> = self
            .bound
            .iter()
            .map(|(c, t)| {
                if t.len() == 1 && t[0] == *c {
                    c.clone()
                } else {
                    format!("{c} → {}", t.join(" + "))
                }
            })
            .collect();
        if !pairs.is_empty() {
            lines.push(format!("  bound: {}", pairs.join(", ")));
        }
        if !self.unbound.is_empty() {
            lines.push(format!(
                "  unbound ({}, ignored): {}",
                self.unbound.len(),
                self.unbound.join(", ")
            ));
        }
        if !self.undriven.is_empty() {
            lines.push(format!(
                "  morph targets no curve drives ({}, left at 0): {}",
                self.undriven.len(),
                self.undriven.join(", ")
            ));
        }
        lines
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MorphTarget;

    #[test]
    fn csv_reads_back_by_name_at_the_same_rate() {
        let names: Vec<String> = ["eyeBlink_L", "jawOpen", "browInnerUp_L", "myShape"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let weights: Vec<f32> = (0..90 * 4).map(|i| (i % 7) as f32 / 7.0).collect();
        let text = livelink_csv(&names, &weights, 30.0).unwrap();
        let header = text.lines().next().unwrap();
        assert!(header.starts_with("Timecode,BlendShapeCount,EyeBlinkLeft,"));
        assert!(header.contains(",TongueOut,browInnerUp_L,myShape,HeadYaw,"));
        let anim = crate::io::livelink::parse_livelink_csv(&text, Path::new("x.csv")).unwrap();
        assert_eq!(anim.fps, 30.0);
        assert_eq!(anim.frame_count(), 90);
        let rig = Mesh {
            positions: vec![[0.0; 3]],
            morph_targets: names
                .iter()
                .map(|n| MorphTarget {
                    name: n.clone(),
                    deltas: vec![[0.0; 3]],
                })
                .collect(),
            ..Mesh::default()
        };
        let crate::animation::AnimationData::Weights { names: curves, .. } = &anim.data else {
            panic!("weights")
        };
        let binding = crate::names::bind_curves(curves, &rig).unwrap();
        for f in [0, 45, 89] {
            let w = binding.rig_weights(anim.frame_weights(f).unwrap());
            for (a, b) in w.iter().zip(&weights[f * 4..f * 4 + 4]) {
                assert!((a - b).abs() < 1e-6, "frame {f}: {w:?}");
            }
        }
        assert_eq!(timecode(61, 30.0), "00:00:02:02.000");
        assert_eq!(arkit_name("mouthSmile_R"), Some("MouthSmileRight"));
        assert_eq!(arkit_name("browInnerUp_L"), None);
    }

    #[test]
    fn the_report_names_every_curve() {
        let rig = Mesh {
            positions: vec![[0.0; 3]],
            morph_targets: ["browInnerUp_L", "browInnerUp_R", "jawOpen", "cheekPuff_L"]
                .iter()
                .map(|n| MorphTarget {
                    name: n.to_string(),
                    deltas: vec![[0.0; 3]],
                })
                .collect(),
            ..Mesh::default()
        };
        let curves: Vec<String> = ["BrowInnerUp", "JawOpen", "TongueOut"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let b = crate::names::bind_curves(&curves, &rig).unwrap();
        let r = BindingReport::new(&curves, &b, &rig);
        assert_eq!(r.unbound, vec!["TongueOut".to_string()]);
        assert_eq!(r.undriven, vec!["cheekPuff_L".to_string()]);
        let text = r.lines().join("\n");
        assert!(text.contains("2 of 3"), "{text}");
        assert!(
            text.contains("BrowInnerUp → browInnerUp_L + browInnerUp_R"),
            "{text}"
        );
        assert!(text.contains("JawOpen → jawOpen"), "{text}");
    }
}
