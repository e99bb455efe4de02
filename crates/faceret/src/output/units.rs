//! How long one unit of a mesh is, so that errors can be printed in millimetres.
//!
//! glTF says metres, but faceret's own characters (the ICT-FaceKit rigs, the demo) are in
//! centimetres, and OBJ files say nothing, so a file's convention is no evidence. In order of
//! preference:
//!
//! 1. the user's `--units`;
//! 2. the bundle manifest: `characters.a|b.units`, or the top-level `units`, either keyed by
//!    character as `faceret-train fit` writes it (`"units": {"a": "cm", "b": "m"}`) or one
//!    value for both; a value is `"m"`, `"cm"`, `"mm"`, `"in"` or metres per unit as a number;
//! 3. the face's size, by the rule `fit` uses (`python/faceret_train/core/units.py`): the distance
//!    from the brow middle (between ibug 21 and 22) to the chin (ibug 8) is 8–14 cm on people
//!    and within 3–40 cm on stylised characters, so read in the mesh's units it says which unit
//!    it is: under 1 → metres, 1 to 60 → centimetres, more → millimetres.

use crate::error::{Error, Result};

/// ibug landmarks of the face height: the two inner brow ends and the chin.
const BROW_LEFT: usize = 21;
const BROW_RIGHT: usize = 22;
const CHIN: usize = 8;

/// Where a unit came from.
#[derive(Debug, Clone, PartialEq)]
pub enum UnitSource {
    /// `--units`.
    Given,
    /// The bundle manifest.
    Manifest,
    /// Read off the face: the brow-middle-to-chin distance, in mesh units.
    FaceSize { height: f64 },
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

    /// "cm (read off the face: brow to chin 11.3 units; --units sets it)" and alike.
    pub fn describe(&self) -> String {
        let name = unit_name(self.metres_per_unit);
        match &self.source {
            UnitSource::Given => format!("{name} (--units)"),
            UnitSource::Manifest => format!("{name} (the bundle's manifest)"),
            UnitSource::FaceSize { height } => format!(
                "{name} (read off the face: brow to chin {height:.3} units; --units sets it)"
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
/// the manifest's, else read off the face at `positions` and its `landmarks` (ibug order, the
/// first 68 used; see the module docs).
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
    if let Some(value) = manifest_entry(manifest, side_key) {
        let text = match value {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Number(n) => n.to_string(),
            other => {
                return Err(Error::invalid(
                    "bundle manifest",
                    format!("'units' of '{side_key}' is {other}, not a unit name or a number"),
                ))
            }
        };
        // the manifest's own words, not those of a wrong --units
        let m = parse_units(&text).map_err(|_| {
            Error::invalid(
                "bundle manifest",
                format!(
                    "the 'units' of character '{side_key}' is '{text}', not m, cm, mm, in or a \
                     positive number of metres per unit (pass --units to override it)"
                ),
            )
        })?;
        return Ok(Units {
            metres_per_unit: m,
            source: UnitSource::Manifest,
        });
    }
    let height = face_height(positions, landmarks)?;
    Ok(Units {
        metres_per_unit: units_from_height(height)?,
        source: UnitSource::FaceSize { height },
    })
}

/// The manifest's unit of one character: `characters.X.units`, else `units.X` when `units`
/// is keyed by character, else `units` itself.
fn manifest_entry<'m>(
    manifest: &'m serde_json::Value,
    side_key: &str,
) -> Option<&'m serde_json::Value> {
    let own = manifest
        .get("characters")
        .and_then(|c| c.get(side_key))
        .and_then(|c| c.get("units"));
    own.or_else(|| match manifest.get("units")? {
        serde_json::Value::Object(by_side) => by_side.get(side_key),
        value => Some(value),
    })
}

/// The distance from the brow middle (between ibug 21 and 22) to the chin (ibug 8), in mesh
/// units, computed in f64 as `face_height` in `python/faceret_train/core/units.py`.
pub fn face_height(positions: &[[f32; 3]], landmarks: &[u32]) -> Result<f64> {
    let point = |l: usize| -> Result<[f64; 3]> {
        let v = *landmarks.get(l).ok_or_else(|| {
            Error::invalid(
                "face size",
                format!("{} landmarks, need the 68 ibug ones", landmarks.len()),
            )
        })?;
        let p = positions.get(v as usize).ok_or_else(|| {
            Error::invalid(
                "face size",
                format!(
                    "landmark {l} is vertex {v}, past the mesh's {}",
                    positions.len()
                ),
            )
        })?;
        Ok(p.map(f64::from))
    };
    let (left, right, chin) = (point(BROW_LEFT)?, point(BROW_RIGHT)?, point(CHIN)?);
    let d: Vec<f64> = (0..3)
        .map(|k| 0.5 * (left[k] + right[k]) - chin[k])
        .collect();
    Ok((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt())
}

/// Metres per unit of a face `height` units from brow middle to chin: under 1 → metres, up to
/// 60 → centimetres, more → millimetres (`units_from_size` in `units.py`).
pub fn units_from_height(height: f64) -> Result<f64> {
    if !(height.is_finite() && height > 0.0) {
        return Err(Error::invalid(
            "face size",
            format!("the brow-to-chin distance is {height}, not a length"),
        ));
    }
    Ok(if height < 1.0 {
        1.0
    } else if height <= 60.0 {
        0.01
    } else {
        0.001
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heights_pick_the_unit_as_python_does() {
        assert_eq!(units_from_height(0.11).unwrap(), 1.0);
        assert_eq!(units_from_height(0.999).unwrap(), 1.0);
        assert_eq!(units_from_height(1.0).unwrap(), 0.01);
        assert_eq!(units_from_height(11.0).unwrap(), 0.01);
        assert_eq!(units_from_height(60.0).unwrap(), 0.01);
        assert_eq!(units_from_height(60.001).unwrap(), 0.001);
        assert_eq!(units_from_height(110.0).unwrap(), 0.001);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(units_from_height(bad).is_err(), "{bad}");
        }
    }

    /// 68 landmarks on vertices 0..68, the brows at y = `h`, the chin at 0.
    fn face(h: f32) -> (Vec<[f32; 3]>, Vec<u32>) {
        let mut p = vec![[0.0f32, 0.5 * h, 0.0]; 68];
        p[BROW_LEFT] = [-1.0, h, 0.0];
        p[BROW_RIGHT] = [1.0, h, 0.0];
        p[CHIN] = [0.0, 0.0, 0.0];
        (p, (0..68).collect())
    }

    #[test]
    fn the_face_height_is_brow_middle_to_chin() {
        let (p, l) = face(11.5);
        assert!((face_height(&p, &l).unwrap() - 11.5).abs() < 1e-12);
        assert!(face_height(&p, &l[..20]).is_err(), "too few landmarks");
        assert!(
            face_height(&p[..10], &l).is_err(),
            "a landmark past the mesh"
        );
    }

    #[test]
    fn units_parse_and_the_manifest_and_flag_win() {
        assert_eq!(parse_units("cm").unwrap(), 0.01);
        assert_eq!(parse_units("0.0254").unwrap(), 0.0254);
        assert!(parse_units("furlong").is_err());
        assert!(parse_units("-1").is_err());
        let (p, l) = face(11.5);
        let none = serde_json::json!({});
        let u = character_units(None, &none, "b", &p, &l).unwrap();
        assert_eq!(u.metres_per_unit, 0.01);
        assert!(
            u.describe().starts_with("cm (read off the face"),
            "{}",
            u.describe()
        );
        let (metres, _) = face(0.115);
        let u = character_units(None, &none, "b", &metres, &l).unwrap();
        assert_eq!(u.metres_per_unit, 1.0);
        // What `faceret-train fit` writes: one unit per character.
        let fitted = serde_json::json!({"units": {"a": "cm", "b": "m"}});
        let u = character_units(None, &fitted, "b", &p, &l).unwrap();
        assert_eq!((u.metres_per_unit, u.source), (1.0, UnitSource::Manifest));
        let u = character_units(None, &fitted, "a", &p, &l).unwrap();
        assert_eq!(u.metres_per_unit, 0.01);
        // A keyed entry without this character: read off the face.
        let only_a = serde_json::json!({"units": {"a": "mm"}});
        let u = character_units(None, &only_a, "b", &p, &l).unwrap();
        assert_eq!(u.source, UnitSource::FaceSize { height: 11.5 });
        let own = serde_json::json!({"characters": {"b": {"units": "mm"}}, "units": "m"});
        let u = character_units(None, &own, "b", &p, &l).unwrap();
        assert_eq!((u.metres_per_unit, u.source), (0.001, UnitSource::Manifest));
        let both = serde_json::json!({"units": 0.0254});
        assert_eq!(
            character_units(None, &both, "a", &p, &l)
                .unwrap()
                .metres_per_unit,
            0.0254
        );
        let bad = serde_json::json!({"units": {"b": "furlong"}});
        assert!(character_units(None, &bad, "b", &p, &l).is_err());
        let u = character_units(Some(1.0), &own, "b", &p, &l).unwrap();
        assert_eq!(u.source, UnitSource::Given);
        assert_eq!(unit_name(0.01), "cm");
    }
}
