//! Pinhole camera intrinsics (OpenCV convention) and the homography between two cameras that
//! share a centre.
//!
//! Pixel (0, 0)'s centre is at (0, 0); a point `(X, Y, Z)` in `Cam` (z forward, x right, y down)
//! projects to `u = fx·X/Z + cx`, `v = fy·Y/Z + cy`.

use nalgebra::{Matrix3, Vector3};

/// Pinhole intrinsics in pixels, with the image size.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// Intrinsics of a `width × height` sensor with full fields of view `hfov`, `vfov` (rad)
    /// measured edge to edge, optical axis through the image centre ((w−1)/2, (h−1)/2).
    pub fn from_fov(width: u32, height: u32, hfov: f64, vfov: f64) -> Self {
        let (w, h) = (width as f64, height as f64);
        Self {
            fx: 0.5 * w / (0.5 * hfov).tan(),
            fy: 0.5 * h / (0.5 * vfov).tan(),
            cx: 0.5 * (w - 1.0),
            cy: 0.5 * (h - 1.0),
            width,
            height,
        }
    }

    /// The camera matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Pixel of a point in the camera frame (z > 0 in front).
    pub fn project(&self, p: &Vector3<f64>) -> (f64, f64) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }
}

/// The homography taking pixels of camera `b` to pixels of camera `a` when both share a centre
/// and `a_from_b` rotates `b`'s axes into `a`'s: `H = K_a · R_ab · K_b⁻¹`. Exact for co-located
/// cameras; for cameras a baseline `d` apart it is the homography at infinite depth, off by
/// `f·d/Z` pixels at depth `Z`.
pub fn homography_between(a: &Intrinsics, b: &Intrinsics, a_from_b: &Matrix3<f64>) -> Matrix3<f64> {
    let kb_inv = b
        .matrix()
        .try_inverse()
        .expect("focal lengths are positive");
    a.matrix() * a_from_b * kb_inv
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_maps_projections_of_the_same_ray() {
        let vis = Intrinsics::from_fov(1024, 1024, 25f64.to_radians(), 25f64.to_radians());
        let tir = Intrinsics::from_fov(640, 512, 31.25f64.to_radians(), 25f64.to_radians());
        let r = nalgebra::Rotation3::from_euler_angles(0.002, -0.001, 0.003).into_inner();
        let h = homography_between(&vis, &tir, &r);
        for p in [
            Vector3::new(0.3, -0.2, 15.0),
            Vector3::new(-1.0, 0.7, 12.0),
            Vector3::zeros() + Vector3::z(),
        ] {
            let (ut, vt) = tir.project(&p);
            let (uv, vv) = vis.project(&(r * p));
            let q = h * Vector3::new(ut, vt, 1.0);
            assert!((q.x / q.z - uv).abs() < 1e-9 && (q.y / q.z - vv).abs() < 1e-9);
        }
        // The optical axes coincide when there is no rotation.
        let h0 = homography_between(&vis, &tir, &Matrix3::identity());
        let c = h0 * Vector3::new(tir.cx, tir.cy, 1.0);
        assert!((c.x - vis.cx).abs() < 1e-12 && (c.y - vis.cy).abs() < 1e-12);
    }
}
