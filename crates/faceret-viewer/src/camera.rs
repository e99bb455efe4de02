//! The orbit camera shared by both views, and the projection math (world ↔ screen, picking
//! rays). No UI types: positions on screen are pixels from the view's top-left corner.
//!
//! Both views use one [`OrbitCamera`] (so they are linked): angles, zoom and pan are relative,
//! and each view frames its own mesh's [`Bounds`] with them. Meshes are +Y up with the face
//! toward +Z, so the default camera looks down −Z at the face.

use nalgebra::{Matrix4, Point3, Vector3, Vector4};

/// Vertical field of view.
pub const FOV_Y: f32 = std::f32::consts::PI / 6.0;
/// How much of the bounding sphere the default view fits (the sphere is loose for a face mask).
const FIT: f32 = 0.85;

/// A bounding sphere: the centre of the axis-aligned box and half its diagonal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub center: [f32; 3],
    pub radius: f32,
}

impl Bounds {
    /// The bounds of `points` (a unit sphere at the origin when there are none).
    pub fn of(points: &[[f32; 3]]) -> Self {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in points {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        if !lo.iter().chain(&hi).all(|c| c.is_finite()) {
            return Bounds {
                center: [0.0; 3],
                radius: 1.0,
            };
        }
        let center = [0, 1, 2].map(|c| 0.5 * (lo[c] + hi[c]));
        let half = [0, 1, 2].map(|c| 0.5 * (hi[c] - lo[c]));
        let radius = (half[0] * half[0] + half[1] * half[1] + half[2] * half[2]).sqrt();
        Bounds {
            center,
            radius: if radius > 1e-6 { radius } else { 1.0 },
        }
    }
}

/// Orbit angles, zoom and pan, relative to the mesh each view shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// Rotation about +Y, radians (0: looking at the face from +Z).
    pub yaw: f32,
    /// Elevation, radians, kept within ±[`OrbitCamera::MAX_PITCH`].
    pub pitch: f32,
    /// Distance factor: 1 frames the mesh, smaller is closer.
    pub zoom: f32,
    /// Shift of the look-at point in the view plane, in bounding radii (x right, y up).
    pub pan: [f32; 2],
}

impl Default for OrbitCamera {
    fn default() -> Self {
        OrbitCamera {
            yaw: 0.0,
            pitch: 0.0,
            zoom: 1.0,
            pan: [0.0, 0.0],
        }
    }
}

impl OrbitCamera {
    pub const MAX_PITCH: f32 = 1.5;
    pub const MIN_ZOOM: f32 = 0.05;
    pub const MAX_ZOOM: f32 = 20.0;
    /// Radians per pixel of mouse drag.
    const ORBIT_SPEED: f32 = 0.008;

    /// Back to the front view that frames the mesh.
    pub fn reset(&mut self) {
        *self = OrbitCamera::default();
    }

    /// Turns the mesh with a mouse drag of (`dx`, `dy`) pixels, the front following the cursor.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        if !(dx.is_finite() && dy.is_finite()) {
            return;
        }
        self.yaw = (self.yaw - dx * Self::ORBIT_SPEED).rem_euclid(std::f32::consts::TAU);
        self.pitch = (self.pitch + dy * Self::ORBIT_SPEED).clamp(-Self::MAX_PITCH, Self::MAX_PITCH);
    }

    /// Multiplies the distance by `factor` (< 1 zooms in).
    pub fn zoom_by(&mut self, factor: f32) {
        if factor.is_finite() && factor > 0.0 {
            self.zoom = (self.zoom * factor).clamp(Self::MIN_ZOOM, Self::MAX_ZOOM);
        }
    }

    /// Moves the mesh with the mouse: a drag of (`dx`, `dy`) pixels in a view `height` pixels
    /// tall moves the point under the cursor along with it (at the look-at depth).
    pub fn pan_by(&mut self, dx: f32, dy: f32, height: f32) {
        if !(dx.is_finite() && dy.is_finite() && height > 0.0) {
            return;
        }
        // The visible height at the look-at point, in bounding radii.
        let visible = 2.0 * self.distance_in_radii() * (FOV_Y / 2.0).tan();
        self.pan[0] -= dx / height * visible;
        self.pan[1] += dy / height * visible;
    }

    /// Camera distance from the look-at point, in bounding radii.
    fn distance_in_radii(&self) -> f32 {
        FIT * self.zoom / (FOV_Y / 2.0).sin()
    }

    /// The view and projection for a view `width` × `height` pixels showing `bounds`.
    pub fn view_projection(&self, bounds: &Bounds, width: f32, height: f32) -> ViewProjection {
        let width = width.max(1.0);
        let height = height.max(1.0);
        let aspect = width / height;
        let r = bounds.radius;
        // Fit the narrower of the two fields of view.
        let fov_x = 2.0 * (aspect * (FOV_Y / 2.0).tan()).atan();
        let fit_fov = FOV_Y.min(fov_x);
        let distance = FIT * self.zoom * r / (fit_fov / 2.0).sin();
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        let back = Vector3::new(sy * cp, sp, cy * cp);
        let right = Vector3::new(cy, 0.0, -sy);
        let up = back.cross(&right);
        let center = Point3::from(bounds.center);
        let target = center + right * (self.pan[0] * r) + up * (self.pan[1] * r);
        let eye = target + back * distance;
        let view = Matrix4::look_at_rh(&eye, &target, &up);
        let near = (distance - 2.5 * r).max(distance * 0.02);
        let far = distance + 2.5 * r;
        let proj = Matrix4::new_perspective(aspect, FOV_Y, near, far);
        ViewProjection {
            view,
            proj,
            view_proj: proj * view,
            eye,
            width,
            height,
        }
    }
}

/// A camera for one view, in pixels of that view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewProjection {
    pub view: Matrix4<f32>,
    pub proj: Matrix4<f32>,
    pub view_proj: Matrix4<f32>,
    pub eye: Point3<f32>,
    pub width: f32,
    pub height: f32,
}

/// A point on screen: pixels from the view's top-left, and the depth in [-1, 1] (nearer is
/// smaller).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScreenPoint {
    pub x: f32,
    pub y: f32,
    pub depth: f32,
}

impl ViewProjection {
    /// Where `p` lands on screen; `None` behind the camera.
    pub fn project(&self, p: [f32; 3]) -> Option<ScreenPoint> {
        let clip = self.view_proj * Vector4::new(p[0], p[1], p[2], 1.0);
        if clip.w <= 1e-9 {
            return None;
        }
        let ndc = clip.xyz() / clip.w;
        Some(ScreenPoint {
            x: (ndc.x + 1.0) * 0.5 * self.width,
            y: (1.0 - ndc.y) * 0.5 * self.height,
            depth: ndc.z,
        })
    }

    /// The ray from the eye through the pixel (`x`, `y`): origin and unit direction.
    pub fn ray(&self, x: f32, y: f32) -> Ray {
        let ndc_x = 2.0 * x / self.width - 1.0;
        let ndc_y = 1.0 - 2.0 * y / self.height;
        let inv = self
            .view_proj
            .try_inverse()
            .unwrap_or_else(Matrix4::identity);
        let far = inv * Vector4::new(ndc_x, ndc_y, 1.0, 1.0);
        let far = far.xyz() / far.w;
        let dir = (far - self.eye.coords).normalize();
        Ray {
            origin: self.eye.coords.into(),
            dir: dir.into(),
        }
    }

    /// Whether a surface at `p` with normal `n` faces the camera.
    pub fn faces_camera(&self, p: [f32; 3], n: [f32; 3]) -> bool {
        let to_eye = self.eye.coords - Vector3::from(p);
        to_eye.dot(&Vector3::from(n)) > 0.0
    }
}

/// A picking ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub origin: [f32; 3],
    pub dir: [f32; 3],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face_bounds() -> Bounds {
        Bounds::of(&[[-7.0, -11.0, -3.0], [7.0, 11.0, 3.0]])
    }

    #[test]
    fn bounds_of_points_and_of_nothing() {
        let b = face_bounds();
        assert_eq!(b.center, [0.0, 0.0, 0.0]);
        assert!((b.radius - (49.0f32 + 121.0 + 9.0).sqrt()).abs() < 1e-5);
        assert_eq!(Bounds::of(&[]).radius, 1.0);
        assert_eq!(Bounds::of(&[[1.0, 2.0, 3.0]]).center, [1.0, 2.0, 3.0]);
    }

    #[test]
    fn default_view_looks_at_the_centre_from_the_front() {
        let b = face_bounds();
        let vp = OrbitCamera::default().view_projection(&b, 800.0, 600.0);
        assert!(vp.eye.z > 10.0 && vp.eye.x.abs() < 1e-4 && vp.eye.y.abs() < 1e-4);
        let c = vp.project(b.center).unwrap();
        assert!((c.x - 400.0).abs() < 1e-3 && (c.y - 300.0).abs() < 1e-3);
        // +X (the subject's left) is on the screen's right, +Y is up.
        let right = vp.project([5.0, 0.0, 0.0]).unwrap();
        let up = vp.project([0.0, 5.0, 0.0]).unwrap();
        assert!(right.x > 400.0 && up.y < 300.0);
        // The face's extent is on screen (the sphere's corners need not be).
        for corner in [
            [-7.0, 0.0, 3.0],
            [7.0, 0.0, 3.0],
            [0.0, 11.0, 0.0],
            [0.0, -11.0, 0.0],
        ] {
            let p = vp.project(corner).unwrap();
            assert!(
                (0.0..800.0).contains(&p.x) && (0.0..600.0).contains(&p.y),
                "{p:?}"
            );
            assert!((-1.0..1.0).contains(&p.depth));
        }
        assert!(vp.faces_camera([0.0, 0.0, 3.0], [0.0, 0.0, 1.0]));
        assert!(!vp.faces_camera([0.0, 0.0, 3.0], [0.0, 0.0, -1.0]));
    }

    #[test]
    fn rays_go_through_the_projected_point() {
        let b = face_bounds();
        let mut cam = OrbitCamera::default();
        cam.orbit(40.0, -25.0);
        cam.zoom_by(0.7);
        cam.pan_by(12.0, 5.0, 600.0);
        let vp = cam.view_projection(&b, 640.0, 480.0);
        let p = [2.0, -3.0, 1.5];
        let s = vp.project(p).unwrap();
        let ray = vp.ray(s.x, s.y);
        let to_p = Vector3::from(p) - Vector3::from(ray.origin);
        let along = to_p.dot(&Vector3::from(ray.dir));
        let miss = (to_p - Vector3::from(ray.dir) * along).norm();
        assert!(along > 0.0 && miss < 1e-3, "miss {miss}");
    }

    #[test]
    fn orbit_zoom_and_pan_move_the_view_and_reset_restores_it() {
        let b = face_bounds();
        let mut cam = OrbitCamera::default();
        let front = cam.view_projection(&b, 400.0, 400.0);
        cam.orbit(100.0, 0.0);
        let turned = cam.view_projection(&b, 400.0, 400.0);
        // Dragging right turns the face with the cursor: its right side (-X) comes forward.
        assert!(turned.eye.x < 0.0, "{:?}", turned.eye);
        cam.orbit(0.0, 1e6);
        assert_eq!(cam.pitch, OrbitCamera::MAX_PITCH);
        cam.reset();
        cam.zoom_by(0.5);
        let near = cam.view_projection(&b, 400.0, 400.0);
        assert!(near.eye.z < front.eye.z);
        cam.zoom_by(1e-9);
        assert_eq!(cam.zoom, OrbitCamera::MIN_ZOOM);
        cam.reset();
        // A pan drag moves the centre with the cursor.
        cam.pan_by(30.0, -20.0, 400.0);
        let panned = cam.view_projection(&b, 400.0, 400.0);
        let c = panned.project(b.center).unwrap();
        assert!(
            (c.x - 230.0).abs() < 0.5 && (c.y - 180.0).abs() < 0.5,
            "{c:?}"
        );
        cam.reset();
        assert_eq!(cam, OrbitCamera::default());
    }
}
