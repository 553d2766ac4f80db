//! The warped-texture scene shared by `tests/frontend.rs` and `tests/vio_reloc.rs`: a seeded
//! "Mondrian" texture (random grey rectangles, lightly blurred) on a plane [`PLANE_DEPTH_M`]
//! ahead of the first camera, seen by a [`W`]×[`H`] pinhole camera (f = [`F_PX`]), each view
//! made by warping the texture with the exact homography of the camera's pose, so every pixel's
//! true position is known.

#![allow(dead_code)]

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vistir::camera::Intrinsics;
use vistir::imgproc::GrayU8;
use vistir::imgproc::warp::{Interpolation, warp_perspective_u8};

pub const W: usize = 320;
pub const H: usize = 240;
pub const F_PX: f64 = 400.0;
/// The texture canvas: three times the view, so warped views never see its edge.
pub const BASE_W: usize = 3 * W;
pub const BASE_H: usize = 3 * H;
/// Depth of the textured plane (m), fronto-parallel to the first camera.
pub const PLANE_DEPTH_M: f64 = 5.0;

pub fn intrinsics() -> Intrinsics {
    Intrinsics {
        fx: F_PX,
        fy: F_PX,
        cx: (W as f64 - 1.0) / 2.0,
        cy: (H as f64 - 1.0) / 2.0,
        width: W as u32,
        height: H as u32,
    }
}

/// The canvas's camera matrix: camera 0's, centred on the canvas.
pub fn base_k() -> Matrix3<f64> {
    Matrix3::new(
        F_PX,
        0.0,
        (BASE_W as f64 - 1.0) / 2.0,
        0.0,
        F_PX,
        (BASE_H as f64 - 1.0) / 2.0,
        0.0,
        0.0,
        1.0,
    )
}

/// Random axis-aligned rectangles of random grey on a mid-grey ground, then a 3×3 box blur
/// (edges a pixel or two wide, as a real optic gives), on the [`BASE_W`]×[`BASE_H`] canvas.
pub fn mondrian(seed: u64) -> GrayU8 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut img = vec![110u8; BASE_W * BASE_H];
    for _ in 0..4000 {
        let (rw, rh) = (rng.random_range(6..36), rng.random_range(6..36));
        let (x0, y0) = (
            rng.random_range(0..BASE_W - rw),
            rng.random_range(0..BASE_H - rh),
        );
        let v: u8 = rng.random_range(20..235);
        for y in y0..y0 + rh {
            img[y * BASE_W + x0..y * BASE_W + x0 + rw].fill(v);
        }
    }
    GrayU8::from_fn(BASE_W, BASE_H, |x, y| {
        let mut s = 0u32;
        for dy in -1i32..=1 {
            for dx in -1i32..=1 {
                let xx = (x as i32 + dx).clamp(0, BASE_W as i32 - 1) as usize;
                let yy = (y as i32 + dy).clamp(0, BASE_H as i32 - 1) as usize;
                s += img[yy * BASE_W + xx] as u32;
            }
        }
        ((s + 4) / 9) as u8
    })
}

/// Pixels of camera 0 → pixels of the camera cam_from_cam0 = (`r`, `t`) for the plane
/// z = [`PLANE_DEPTH_M`] of camera 0: K (R + t nᵀ/d) K⁻¹.
pub fn pixels_from_cam0(r: &Rotation3<f64>, t: &Vector3<f64>) -> Matrix3<f64> {
    let k = intrinsics().matrix();
    let n = Vector3::z();
    k * (r.matrix() + t * n.transpose() / PLANE_DEPTH_M) * k.try_inverse().unwrap()
}

/// The view of the texture canvas `base` from the camera cam_from_cam0 = (`r`, `t`).
pub fn view(base: &GrayU8, r: &Rotation3<f64>, t: &Vector3<f64>) -> GrayU8 {
    // Canvas pixels are camera-0 pixels shifted by the canvas centre.
    let cam0_from_base = intrinsics().matrix() * base_k().try_inverse().unwrap();
    let h = pixels_from_cam0(r, t) * cam0_from_base;
    warp_perspective_u8(base, &h, W, H, Interpolation::Linear, 0).unwrap()
}
