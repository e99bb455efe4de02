//! The similarity (scale, rotation or reflection, translation) between two vertex-for-vertex
//! copies of one mesh: how the bundle's target character sits in a user's file (an avatar in
//! metres whose face the bundle knows in centimetres, under a node transform, turned).
//! Motion found in one space is carried to the other through it.

use nalgebra::{Matrix3, Vector3};

/// `to ≈ scale · rotation · from + translation` (rotation orthogonal, possibly a reflection).
#[derive(Debug, Clone, PartialEq)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

/// A fitted similarity and how well it fits.
#[derive(Debug, Clone)]
pub struct SimilarityFit {
    pub similarity: Similarity,
    /// The largest distance between a mapped `from` vertex and its `to` vertex.
    pub max_residual: f64,
    /// The diagonal of `to`'s bounding box (the scale `max_residual` is judged against).
    pub size: f64,
}

impl SimilarityFit {
    /// The fit's worst residual relative to the mesh's size.
    pub fn relative_residual(&self) -> f64 {
        if self.size > 0.0 {
            self.max_residual / self.size
        } else {
            self.max_residual
        }
    }
}

impl Similarity {
    pub fn identity() -> Similarity {
        Similarity {
            scale: 1.0,
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// Least-squares fit (Umeyama) of `to` from `from`, vertex by vertex. `None` when the
    /// counts differ, either is empty, or `from` has no extent.
    pub fn fit(from: &[[f32; 3]], to: &[[f32; 3]]) -> Option<SimilarityFit> {
        if from.len() != to.len() || from.is_empty() {
            return None;
        }
        let n = from.len() as f64;
        let v = |p: &[f32; 3]| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let mean_from = from.iter().map(v).sum::<Vector3<f64>>() / n;
        let mean_to = to.iter().map(v).sum::<Vector3<f64>>() / n;
        let mut cov = Matrix3::zeros();
        let mut var_from = 0.0;
        for (a, b) in from.iter().zip(to) {
            let x = v(a) - mean_from;
            let y = v(b) - mean_to;
            cov += y * x.transpose();
            var_from += x.norm_squared();
        }
        if !(var_from > 0.0 && var_from.is_finite()) {
            return None;
        }
        let svd = cov.svd(true, true);
        let (u, vt) = (svd.u?, svd.v_t?);
        // The orthogonal factor of the polar decomposition: a rotation or a reflection,
        // whichever fits (a mirrored avatar is still the same mesh).
        let rotation = u * vt;
        let scale = svd.singular_values.sum() / var_from;
        let translation = mean_to - scale * rotation * mean_from;
        let similarity = Similarity {
            scale,
            rotation,
            translation,
        };
        let mut max_residual = 0.0f64;
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for (a, b) in from.iter().zip(to) {
            let y = v(b);
            max_residual = max_residual.max((similarity.point(v(a)) - y).norm());
            lo = lo.inf(&y);
            hi = hi.sup(&y);
        }
        Some(SimilarityFit {
            similarity,
            max_residual,
            size: (hi - lo).norm(),
        })
    }

    pub fn point(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.scale * self.rotation * p + self.translation
    }

    /// A point carried over, in f32.
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let q = self.point(Vector3::new(p[0].into(), p[1].into(), p[2].into()));
        [q.x as f32, q.y as f32, q.z as f32]
    }

    /// The similarity that undoes this one (`scale > 0`).
    pub fn inverse(&self) -> Similarity {
        let rotation = self.rotation.transpose();
        Similarity {
            scale: 1.0 / self.scale,
            translation: -(rotation * self.translation) / self.scale,
            rotation,
        }
    }

    /// Whether it moves no point of a mesh of size `size` by more than `tolerance · size`
    /// (within a box of that size around the origin): the identity up to rounding.
    pub fn is_identity(&self, size: f64, tolerance: f64) -> bool {
        (self.scale - 1.0).abs() <= tolerance
            && (self.rotation - Matrix3::identity()).norm() <= tolerance
            && self.translation.norm() <= tolerance * size.max(f64::MIN_POSITIVE)
    }

    /// An offset (morph-target delta) carried over: `scale · rotation · d`.
    pub fn offset(&self, d: [f32; 3]) -> [f32; 3] {
        let q = self.scale * self.rotation * Vector3::new(d[0].into(), d[1].into(), d[2].into());
        [q.x as f32, q.y as f32, q.z as f32]
    }

    /// An offset carried back: the inverse of [`Similarity::offset`].
    pub fn offset_back(&self, d: [f32; 3]) -> [f32; 3] {
        let q = self.rotation.transpose() * Vector3::new(d[0].into(), d[1].into(), d[2].into())
            / self.scale;
        [q.x as f32, q.y as f32, q.z as f32]
    }

    /// A normal offset carried over. Normals computed from the carried triangles turn with the
    /// rotation and flip with a reflection (the cross product of mirrored edges).
    pub fn normal_offset(&self, d: [f32; 3]) -> [f32; 3] {
        let sign = self.rotation.determinant().signum();
        let q = sign * self.rotation * Vector3::new(d[0].into(), d[1].into(), d[2].into());
        [q.x as f32, q.y as f32, q.z as f32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scaled_turned_moved_copy_is_found_exactly() {
        let from: Vec<[f32; 3]> = (0..50)
            .map(|i| {
                let t = i as f32 * 0.37;
                [t.sin() * 10.0, t.cos() * 7.0, (t * 1.3).sin() * 3.0]
            })
            .collect();
        let (c, s) = (0.6f64.cos(), 0.6f64.sin());
        let r = Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
        let to: Vec<[f32; 3]> = from
            .iter()
            .map(|p| {
                let q = 0.01 * r * Vector3::new(p[0].into(), p[1].into(), p[2].into())
                    + Vector3::new(0.0, 1.6, 0.05);
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let fit = Similarity::fit(&from, &to).unwrap();
        assert!(fit.relative_residual() < 1e-6, "{fit:?}");
        assert!((fit.similarity.scale - 0.01).abs() < 1e-9);
        let d = fit.similarity.offset([1.0, 2.0, 3.0]);
        let back = fit.similarity.offset_back(d);
        for k in 0..3 {
            assert!((back[k] - [1.0, 2.0, 3.0][k]).abs() < 1e-5, "{back:?}");
        }
        let inverse = fit.similarity.inverse();
        let round_trip = inverse.apply(fit.similarity.apply(from[7]));
        for k in 0..3 {
            assert!((round_trip[k] - from[7][k]).abs() < 1e-4, "{round_trip:?}");
        }
        assert!(!fit.similarity.is_identity(fit.size, 1e-5));
        assert!(Similarity::fit(&from, &from)
            .unwrap()
            .similarity
            .is_identity(1.0, 1e-6));
        // A mirrored copy fits too, through a reflection.
        let mirrored: Vec<[f32; 3]> = to.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        let fit = Similarity::fit(&from, &mirrored).unwrap();
        assert!(fit.relative_residual() < 1e-6);
        assert!(fit.similarity.rotation.determinant() < 0.0);
        // Another shape does not.
        let other: Vec<[f32; 3]> = from.iter().rev().copied().collect();
        assert!(Similarity::fit(&from, &other).unwrap().relative_residual() > 0.05);
        assert!(Similarity::fit(&from, &from[1..]).is_none());
    }
}
