//! TIR → VIS registration: a scene that depends only on the viewing direction, rendered by both
//! cameras of a scenario, must line up after `register_tir` to within the interpolation error.

use nalgebra::Vector3;
use vistir::fusion::pipeline::{Registration, register_tir, upscale_stage};
use vistir::imgproc::warp::Interpolation;
use vistir::imgproc::{Gray, GrayU8};
use vistir::scenario::Scenario;

/// A smooth pattern on the sky, in VIS camera axes: periods of ~60 VIS pixels.
fn sky(d: &Vector3<f64>) -> f64 {
    let (x, y) = (d.x / d.z, d.y / d.z);
    128.0 + 60.0 * (x * 40.0).sin() * (y * 33.0 + 0.4).cos()
}

fn render(k: &vistir::camera::Intrinsics, vis_from_cam: &nalgebra::Matrix3<f64>) -> GrayU8 {
    let k_inv = k.matrix().try_inverse().unwrap();
    Gray::from_fn(k.width as usize, k.height as usize, |u, v| {
        let d = vis_from_cam * (k_inv * Vector3::new(u as f64, v as f64, 1.0));
        sky(&d).round().clamp(0.0, 255.0) as u8
    })
}

/// Measured (15m-range cameras; and with the TIR turned by a rotation vector of
/// (0.2, −0.3, 0.5)°): mean |Δ| 0.23 / 0.22 DN, max 1 / 1 DN over the pixels the TIR covers.
/// Bounds: 0.5 DN mean and 2 DN max — two resamplings (bicubic ×1.6, then bilinear ×1.26) of a
/// pattern whose slope reaches ~6 DN/px, plus the 8-bit rounding of both renders.
#[test]
fn registered_tir_lines_up_with_vis() {
    const MEAN_TOL_DN: f64 = 0.5;
    const MAX_TOL_DN: i32 = 2;
    for rotvec_deg in [[0.0, 0.0, 0.0], [0.2, -0.3, 0.5]] {
        let mut s = Scenario::builtin("15m-range").unwrap();
        s.cameras.tir_mounting.vis_from_tir_rotvec_deg = rotvec_deg;
        let (kv, kt) = (s.cameras.vis.intrinsics(), s.cameras.tir.intrinsics());
        let vis = render(&kv, &nalgebra::Matrix3::identity());
        let tir = render(&kt, &s.cameras.tir_mounting.vis_from_tir());
        let reg = Registration {
            vis_width: vis.width(),
            vis_height: vis.height(),
            vis_from_tir: s.cameras.vis_from_tir_homography(),
        };
        let out = register_tir(&tir, &reg, Interpolation::Linear).unwrap();
        // Compare where the TIR sees: VIS pixels whose TIR source lies 3 px inside its frame.
        let tir_from_vis = reg.vis_from_tir.try_inverse().unwrap();
        let inside = |x: usize, y: usize| {
            let q = tir_from_vis * Vector3::new(x as f64, y as f64, 1.0);
            let (u, v) = (q.x / q.z, q.y / q.z);
            u >= 3.0 && v >= 3.0 && u <= kt.width as f64 - 4.0 && v <= kt.height as f64 - 4.0
        };
        let (mut sum, mut n, mut worst) = (0.0, 0usize, 0i32);
        for y in 8..vis.height() - 8 {
            for x in 8..vis.width() - 8 {
                if !inside(x, y) {
                    continue;
                }
                let d = (out.get(x, y) as i32 - vis.get(x, y) as i32).abs();
                sum += d as f64;
                n += 1;
                worst = worst.max(d);
            }
        }
        assert!(
            n > vis.width() * vis.height() * 8 / 10,
            "most of the VIS frame is compared ({n} px)"
        );
        let mean = sum / n as f64;
        eprintln!(
            "registration, TIR turned by {rotvec_deg:?}°: mean |Δ| = {mean:.3} DN, max {worst} DN"
        );
        assert!(
            mean < MEAN_TOL_DN && worst <= MAX_TOL_DN,
            "mean {mean}, max {worst}"
        );
    }
}

#[test]
fn upscale_stage_matches_the_paper() {
    // 640×512 → 1024×819, padded by 102 rows above (and 103 below) to 1024×1024.
    let st = upscale_stage(640, 512, 1024, 1024);
    assert_eq!((st.width, st.height, st.left, st.top), (1024, 819, 0, 102));
    // The affine map sends TIR pixel centres where OpenCV's resize puts them.
    let p = st.padded_from_tir * Vector3::new(0.0, 0.0, 1.0);
    assert!((p.x - (0.5 * 1.6 - 0.5)).abs() < 1e-12);
    assert!((p.y - (0.5 * 819.0 / 512.0 - 0.5 + 102.0)).abs() < 1e-12);
}
