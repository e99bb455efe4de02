//! How long one unit of a mesh is, so that errors can be printed in millimetres.
//!
//! glTF says metres, but faceret's own characters (the ICT-FaceKit rigs, the demo) are in
//! centimetres, and OBJ files say nothing. In order of preference: the user's `--units`, a
//! `units` entry of the bundle manifest (`characters.a|b.units` or top-level `units`: `"m"`,
//! `"cm"`, `"mm"`, `"in"` or metres per unit as a number), else a guess from the face's size:
//! the span (largest bounding-box side) of the 68 ibug landmarks, chin to brows and ear to ear,
//! is about 0.15 m on a human face; the unit that brings the span closest to that (on a log
//! scale) wins: span < 1.5 → metres, < 47 → centimetres, else millimetres. A stylised face
//! within a factor of ten of human size is read right.

use crate::error::{Error, Result};

/// A typical span of the 68 ibug landmarks on a human face, in metres.
const TYPICAL_FACE_SPAN_M: f64 = 0.15;

/// Where a unit came from.
#[derive(Debug, Clone, PartialEq)]
pub enum UnitSource {
    /// `--units`.
    Given,
    /// The bundle manifest.
    Manifest,
    /// Guessed from the landmark span (in mesh units).
    FaceSize { span: f64 },
}

/// A mesh unit: its length in metres, its name and where that came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Units {
    pub metres_per_unit: f64,
    pub source: UnitSource,
}

impl Units {
    /// Millimetres per mesh unit.
    pub fn mm(&self) -> f64 {
        self.metres_per_unit * 1000.0
    }

    /// "cm (guessed from the face's size: landmark span 20.3 units; --units to set)" and alike.
    pub fn describe(&self) -> String {
        let name = unit_name(self.metres_per_unit);
        match &self.source {
            UnitSource::Given => format!("{name} (--units)"),
            UnitSource::Manifest => format!("{name} (the bundle's manifest)"),
            UnitSource::FaceSize { span } => format!(
                "{name} (guessed from the face's size: landmark span {span:.3} units; --units \
                 sets it)"
            ),
        }
    }
}

/// The name of a common unit, else "N m".
pub fn unit_name(metres_per_unit: f64) -> String {
    for (name, m) in NAMED {
        if (metres_per_unit / m - 1.0).abs() < 1e-9 {
            return name.to_string();
        }
    }
    format!("{metres_per_unit} m")
}

const NAMED: [(&str, f64); 4] = [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("in", 0.0254)];

/// `m`, `cm`, `mm`, `in` or a positive number of metres per unit.
pub fn parse_units(text: &str) -> Result<f64> {
    let t = text.trim();
    if let Some((_, m)) = NAMED.iter().find(|(n, _)| n.eq_ignore_ascii_case(t)) {
        return Ok(*m);
    }
    match t.parse::<f64>() {
        Ok(m) if m.is_finite() && m > 0.0 => Ok(m),
        _ => Err(Error::invalid(
            "units",
            format!("'{text}' is not m, cm, mm, in or a positive number of metres per unit"),
        )),
    }
}

/// The unit of character `side_key` ("a" or "b") of a bundle: `given` (metres per unit), else
/// the manifest's, else the guess from the landmark span of `positions` at `landmarks` (the
/// first 68 are used).
pub fn character_units(
    given: Option<f64>,
    manifest: &serde_json::Value,
    side_key: &str,
    positions: &[[f32; 3]],
    landmarks: &[u32],
) -> Result<Units> {
    if let Some(m) = given {
        return Ok(Units {
            metres_per_unit: m,
            source: UnitSource::Given,
        });
    }
    let entry = manifest
        .get("characters")
        .and_then(|c| c.get(side_key))
        .and_then(|c| c.get("units"))
        .or_else(|| manifest.get("units"));
    if let Some(value) = entry {
        let m = match value {
            serde_json::Value::String(s) => parse_units(s),
            serde_json::Value::Number(n) => parse_units(&n.to_string()),
            other => Err(Error::invalid(
                "bundle manifest",
                format!("'units' is {other}, not a unit name or a number"),
            )),
        }?;
        return Ok(Units {
            metres_per_unit: m,
            source: UnitSource::Manifest,
        });
    }
    let span = landmark_span(positions, landmarks);
    Ok(Units {
        metres_per_unit: guess_from_span(span),
        source: UnitSource::FaceSize { span },
    })
}

/// The largest side of the bounding box of the first 68 landmarks (all vertices when there
/// are no landmarks).
pub fn landmark_span(positions: &[[f32; 3]], landmarks: &[u32]) -> f64 {
    let points: Vec<[f32; 3]> = if landmarks.is_empty() {
        positions.to_vec()
    } else {
        landmarks
            .iter()
            .take(68)
            .filter_map(|&i| positions.get(i as usize).copied())
            .collect()
    };
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &points {
        for k in 0..3 {
            lo[k] = lo[k].min(f64::from(p[k]));
            hi[k] = hi[k].max(f64::from(p[k]));
        }
    }
    (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max)
}

/// Metres, centimetres or millimetres: whichever puts `span` closest to a human face's.
pub fn guess_from_span(span: f64) -> f64 {
    let candidates = [1.0, 0.01, 0.001];
    let score = |m: f64| ((span * m) / TYPICAL_FACE_SPAN_M).ln().abs();
    if !(span.is_finite() && span > 0.0) {
        return 1.0;
    }
    candidates
        .into_iter()
        .min_by(|&a, &b| score(a).total_cmp(&score(b)))
        .unwrap_or(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_pick_the_plausible_unit() {
        assert_eq!(guess_from_span(0.16), 1.0);
        assert_eq!(guess_from_span(1.4), 1.0);
        assert_eq!(guess_from_span(1.6), 0.01);
        assert_eq!(guess_from_span(20.0), 0.01);
        assert_eq!(guess_from_span(46.0), 0.01);
        assert_eq!(guess_from_span(48.0), 0.001);
        assert_eq!(guess_from_span(160.0), 0.001);
        assert_eq!(guess_from_span(0.0), 1.0);
    }

    #[test]
    fn units_parse_and_the_manifest_and_flag_win() {
        assert_eq!(parse_units("cm").unwrap(), 0.01);
        assert_eq!(parse_units("0.0254").unwrap(), 0.0254);
        assert!(parse_units("furlong").is_err());
        assert!(parse_units("-1").is_err());
        let p = vec![[0.0, 0.0, 0.0], [0.0, 20.0, 0.0]];
        let none = serde_json::json!({});
        let u = character_units(None, &none, "b", &p, &[]).unwrap();
        assert_eq!(u.metres_per_unit, 0.01);
        assert!(u.describe().starts_with("cm (guessed"), "{}", u.describe());
        let m = serde_json::json!({"characters": {"b": {"units": "mm"}}});
        let u = character_units(None, &m, "b", &p, &[]).unwrap();
        assert_eq!((u.metres_per_unit, u.source), (0.001, UnitSource::Manifest));
        let u = character_units(Some(1.0), &m, "b", &p, &[]).unwrap();
        assert_eq!(u.source, UnitSource::Given);
        assert_eq!(unit_name(0.01), "cm");
    }
}
