//! The reference picture of the landmark numbering: a canonical 2D layout of the 68 ibug
//! points (after the construction of the demo characters' landmarks in
//! `python/faceret_train/characters/demo/`, with the source character's proportions and
//! rounder, wider eyes for legibility), the 20 extra points by faceret's own rules, point names
//! and the contours to draw.
//!
//! Coordinates are canonical face coordinates: u across the face (−1 the subject's right, on
//! the viewer's left), v up (−1 the chin). The picture is drawn with y = −v.

use faceret::landmarks::{EXTRA_COUNT, EXTRA_RULES, IBUG_COUNT, LANDMARK_COUNT};

const BROW_V: f64 = 0.34;
const EYE_U: f64 = 0.40;
const EYE_V: f64 = 0.19;
const EYE_W: f64 = 0.16;
/// Eye openings, wider than the demo's so the lid points separate in a small picture.
const EYE_OPEN_UP: f64 = 0.075;
const EYE_OPEN_LO: f64 = 0.06;
const NOSE_TIP_V: f64 = -0.20;
const NOSE_WIDTH: f64 = 1.0;
const MOUTH_V: f64 = -0.52;
const MOUTH_W: f64 = 0.33;
/// Inner-lip points of a closed mouth coincide; the picture opens the mouth this much.
const INNER_LIP_GAP: f64 = 0.025;

fn mouth_line(u: f64) -> f64 {
    MOUTH_V - 0.015 * (u / MOUTH_W).powi(2)
}

/// The 68 ibug points in canonical (u, v).
pub fn ibug_layout() -> Vec<[f64; 2]> {
    let mut pts: Vec<[f64; 2]> = Vec::with_capacity(IBUG_COUNT);
    // 0-16 jaw line, from the subject's right at eye level, under the chin, to the left.
    for k in 0..17 {
        let phi = (174.0 + 12.0 * k as f64).to_radians();
        pts.push([0.965 * phi.cos(), 0.965 * phi.sin()]);
    }
    // 17-21 right brow (outer → inner), 22-26 left brow (inner → outer).
    let brow: Vec<f64> = (0..5)
        .map(|i| 0.64 - (0.64 - 0.13) * i as f64 / 4.0)
        .collect();
    let brow_v =
        |bu: f64| BROW_V + 0.015 - 0.05 * bu * bu + 0.03 * (std::f64::consts::PI * bu / 0.7).sin();
    for &bu in &brow {
        pts.push([-bu, brow_v(bu)]);
    }
    for &bu in brow.iter().rev() {
        pts.push([bu, brow_v(bu)]);
    }
    // 27-30 nose bridge down to the tip, 31-35 under the nose (right → left).
    for i in 0..4 {
        let t = i as f64 / 3.0;
        pts.push([0.0, (1.0 - t) * (EYE_V + 0.02) + t * (NOSE_TIP_V + 0.01)]);
    }
    for k in 0..5 {
        let d = (k as f64 - 2.0).abs();
        pts.push([
            (k as f64 - 2.0) * 0.055 * NOSE_WIDTH,
            NOSE_TIP_V - 0.07 + 0.02 * d / 2.0,
        ]);
    }
    // 36-41 right eye from its outer corner, 42-47 left eye from its inner corner (both at −u).
    let ring = [
        (-1.0, 0.0),
        (-0.4, 1.0),
        (0.4, 1.0),
        (1.0, 0.0),
        (0.4, -1.0),
        (-0.4, -1.0),
    ];
    for sgn in [-1.0, 1.0] {
        for (t, lid) in ring {
            let eu = sgn * EYE_U + t * 0.97 * EYE_W;
            let prof: f64 = 1.0 - t * t;
            let open = if lid > 0.0 { EYE_OPEN_UP } else { EYE_OPEN_LO };
            pts.push([eu, EYE_V + open * prof.sqrt() * lid]);
        }
    }
    // 48-59 outer lip from the right corner over the upper lip and back under the lower lip.
    let outer = [
        (-1.04, 0.0),
        (-0.62, 0.06),
        (-0.27, 0.08),
        (0.0, 0.07),
        (0.27, 0.08),
        (0.62, 0.06),
        (1.04, 0.0),
        (0.6, -0.075),
        (0.28, -0.1),
        (0.0, -0.105),
        (-0.28, -0.1),
        (-0.6, -0.075),
    ];
    for (t, dv) in outer {
        pts.push([t * MOUTH_W, mouth_line(t * MOUTH_W) + dv]);
    }
    // 60-67 inner lip: right corner, upper ×3, left corner, lower ×3 (left → right).
    let inner = [
        (-0.88, 0.0),
        (-0.45, 1.0),
        (0.0, 1.0),
        (0.45, 1.0),
        (0.88, 0.0),
        (0.45, -1.0),
        (0.0, -1.0),
        (-0.45, -1.0),
    ];
    for (t, side) in inner {
        pts.push([t * MOUTH_W, mouth_line(t * MOUTH_W) + side * INNER_LIP_GAP]);
    }
    pts
}

/// All 88 points: the 68 and the 20 extra ones at their rules' target points.
pub fn layout88() -> Vec<[f64; 2]> {
    let mut pts = ibug_layout();
    let base = pts.clone();
    for rule in &EXTRA_RULES {
        let mut acc = [0.0f64; 2];
        for &(i, w) in rule.terms {
            acc[0] += w * base[i][0];
            acc[1] += w * base[i][1];
        }
        pts.push(acc);
    }
    debug_assert_eq!(pts.len(), LANDMARK_COUNT);
    pts
}

/// Polylines of the picture (indices into the layout) and whether each is closed.
pub const CONTOURS: [(usize, usize, bool); 9] = [
    (0, 16, false),
    (17, 21, false),
    (22, 26, false),
    (27, 30, false),
    (31, 35, false),
    (36, 41, true),
    (42, 47, true),
    (48, 59, true),
    (60, 67, true),
];

/// A readable name of landmark `i` (0..88), e.g. "right eye, outer corner".
pub fn landmark_name(i: usize) -> String {
    const RIGHT_EYE: [&str; 6] = [
        "outer corner",
        "upper lid, outer",
        "upper lid, inner",
        "inner corner",
        "lower lid, inner",
        "lower lid, outer",
    ];
    const LEFT_EYE: [&str; 6] = [
        "inner corner",
        "upper lid, inner",
        "upper lid, outer",
        "outer corner",
        "lower lid, outer",
        "lower lid, inner",
    ];
    match i {
        8 => "chin (jaw 8)".into(),
        0..=16 => format!(
            "jaw {i} ({})",
            if i < 8 { "subject's right" } else { "left" }
        ),
        17..=21 => format!("right brow {} (outer to inner)", i - 16),
        22..=26 => format!("left brow {} (inner to outer)", i - 21),
        27..=29 => format!("nose bridge {}", i - 26),
        30 => "nose tip".into(),
        31..=35 => format!("under the nose {} (right to left)", i - 30),
        36..=41 => format!("right eye, {}", RIGHT_EYE[i - 36]),
        42..=47 => format!("left eye, {}", LEFT_EYE[i - 42]),
        48 => "mouth, right corner".into(),
        49..=53 => format!("upper lip, outer {}", i - 48),
        54 => "mouth, left corner".into(),
        55..=59 => format!("lower lip, outer {}", i - 54),
        60 => "inner lip, right corner".into(),
        61..=63 => format!("upper lip, inner {}", i - 60),
        64 => "inner lip, left corner".into(),
        65..=67 => format!("lower lip, inner {}", i - 64),
        68..=87 => format!("{} (derived)", EXTRA_RULES[i - IBUG_COUNT].name),
        _ => format!("landmark {i}"),
    }
}

/// Number of points the editor places by hand.
pub const EDITABLE: usize = IBUG_COUNT;
/// Number of points derived from them.
pub const DERIVED: usize = EXTRA_COUNT;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_has_88_distinct_points_in_the_expected_places() {
        let pts = layout88();
        assert_eq!(pts.len(), 88);
        for (i, a) in pts.iter().enumerate() {
            for b in &pts[..i] {
                assert!((a[0] - b[0]).hypot(a[1] - b[1]) > 1e-4, "{i} repeats");
            }
        }
        // Chin at the bottom centre, the subject's right side at −u, eyes above the nose tip,
        // mouth below it, brows above the eyes, forehead above the brows.
        assert!(pts[8][0].abs() < 1e-9 && pts[8][1] < -0.9);
        assert!(pts[0][0] < -0.9 && pts[16][0] > 0.9);
        assert!(pts[36][0] < 0.0 && pts[45][0] > 0.0);
        assert!(pts[37][1] > pts[30][1] && pts[51][1] < pts[30][1]);
        assert!(pts[19][1] > pts[37][1] && pts[68][1] > pts[19][1]);
        assert!(
            pts[62][1] > pts[66][1],
            "the inner lips are apart in the picture"
        );
    }

    #[test]
    fn every_landmark_has_a_name() {
        for i in 0..LANDMARK_COUNT {
            assert!(!landmark_name(i).is_empty());
        }
        assert_eq!(landmark_name(36), "right eye, outer corner");
        assert_eq!(landmark_name(87), "chin (derived)");
        assert_eq!(EDITABLE + DERIVED, LANDMARK_COUNT);
    }
}
