//! Per-frame latency of the monocular frontend (`slam::frontend::Frontend::process`) on a
//! 1024×1024 frame with ~300 live tracks, Kimera-VIO's parameters: the VIS camera of the
//! scenarios (25° field of view, f ≈ 2309 px) alternates between two views of
//! Gaussian-blurred noise (`benches/common::blurred_noise`, seed 2024) 0.3° of pan and 0.2° of
//! roll apart (≈ 12 px of image motion), the gyro rotation given, frames 10 s apart.
//!
//! * `keyframe`: Kimera's keyframe policy at 0.1 Hz, so every frame is a keyframe — pyramid,
//!   gyro-predicted KLT of the ~300 tracks, 2-point RANSAC, then GFTT on the whole frame to top
//!   up to 300 (what the scenarios run);
//! * `tracking_only`: the keyframe interval set to 10⁶ s — pyramid, KLT, RANSAC only.
//!
//! One thread (a rayon pool of 1) and two. Run with `cargo bench --bench frontend`.
//!
//! The views differ by a pure rotation, so verification takes the rotation-only path (median
//! derotated parallax 1e-5 rad < `low_parallax_rad`); the 2-point RANSAC (≤ 100 samples × ~300
//! residuals) is not in these figures. In `tracking_only` the tracks age out together every 25
//! frames, and that frame is a keyframe (`min_tracks`).
//!
//! Measured 2026-12-23 on the 2-core machine (AMD EPYC, load ≈ 1.8 from the host), three runs,
//! criterion's means: `keyframe` 15.3–19.8 ms on 1 thread and 10.4–12.3 ms on 2;
//! `tracking_only` 3.4–3.5 ms and 2.3–3.0 ms. The keyframe's cost is the full-frame GFTT +
//! cornerSubPix top-up (the tracking part is the `tracking_only` figure). The figures first
//! written here (115.7 and 24.3 ms, 2026-12-13) came from a machine loaded to ≈ 8 and from the
//! frontend before the later work on KLT, GFTT and the pyramid (SSE2/AVX2 kernels, GFTT on the
//! mask's box only, pyramids rebuilt in place).

mod common;

use common::blurred_noise;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Rotation3, Vector3};
use vistir::camera::Intrinsics;
use vistir::frames::{Cam, Rot3};
use vistir::imgproc::warp::{Interpolation, warp_perspective_u8};
use vistir::slam::frontend::{Frontend, FrontendParams, KeyframePolicy};

const SIDE: usize = 1024;

fn frontend(c: &mut Criterion) {
    let intr = Intrinsics::from_fov(
        SIDE as u32,
        SIDE as u32,
        25f64.to_radians(),
        25f64.to_radians(),
    );
    let k = intr.matrix();
    let r = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.3f64.to_radians())
        * Rotation3::from_axis_angle(&Vector3::z_axis(), 0.2f64.to_radians());
    let a = blurred_noise(SIDE, SIDE, 2024);
    let h = k * r.matrix() * k.try_inverse().expect("K");
    let b = warp_perspective_u8(&a, &h, SIDE, SIDE, Interpolation::Linear, 0).expect("warp");
    // b's camera is r · a's: cam_b_from_cam_a = r, so going a → b passes cam_a_from_cam_b = rᵀ.
    let a_from_b: Rot3<Cam, Cam> = Rot3::from_matrix_unchecked(&r.matrix().transpose());
    let b_from_a = a_from_b.inverse();
    let pools: Vec<(usize, rayon::ThreadPool)> = [1, 2]
        .into_iter()
        .map(|n| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .expect("pool");
            (n, pool)
        })
        .collect();
    let mut group = c.benchmark_group("frontend_1024x1024_300");
    group.sample_size(30);
    for (name, interval) in [("keyframe", 10.0), ("tracking_only", 1e6)] {
        let params = FrontendParams {
            keyframe: KeyframePolicy {
                max_interval_s: interval,
                ..KeyframePolicy::default()
            },
            ..FrontendParams::default()
        };
        for (n, pool) in &pools {
            let mut f = Frontend::new(params.clone(), intr, (SIDE, SIDE)).expect("frontend");
            let first = f.process(0.0, &a, None, None).expect("first frame");
            assert!(
                first.observations.len() >= 290,
                "{}",
                first.observations.len()
            );
            let mut k = 1usize;
            group.bench_function(format!("{name}_{n}thread"), |bch| {
                bch.iter(|| {
                    // Ping-pong a → b → a …: the tracks stay ~300 and in view.
                    let (img, rot) = if k % 2 == 1 {
                        (&b, a_from_b)
                    } else {
                        (&a, b_from_a)
                    };
                    let out = pool
                        .install(|| f.process(10.0 * k as f64, img, None, Some(rot)))
                        .expect("process");
                    k += 1;
                    out.observations.len()
                })
            });
            let s = f.last_stats();
            println!("{name}_{n}thread: last frame {s:?}");
        }
    }
    group.finish();
}

criterion_group!(benches, frontend);
criterion_main!(benches);
