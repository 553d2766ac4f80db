//! Bicubic resize and perspective warp on 8-bit Gaussian-blurred uniform noise (ChaCha8 seed 2024,
//! blurred by the separable binomial kernel [1 4 6 4 1]/16, replicated borders):
//!
//! * `resize_cubic_u8_640x512_to_1024x819` — the paper's TIR → VIS upscale;
//! * `warp_perspective_u8_1024x1024_linear` — a TIR→VIS-like homography: scale 1.25 about the
//!   image centre plus a 0.3 px shift in x and y, bilinear, constant border 0.
//!
//! vistir single-threaded and, with `--features oracle-opencv`, OpenCV 4.6 on the same images in
//! the same process with 1 and with 2 threads (SPECS §12 anchors: resize 1.29 / 0.75 ms, warp
//! 5.72 / 2.88 ms). Each group first checks that vistir and OpenCV agree bit for bit.
//!
//! Run with `cargo bench --features oracle-opencv --bench resize_warp`.

mod common;

use common::blurred_noise;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Matrix3;
use std::hint::black_box;
use vistir::imgproc::resize::resize_cubic_u8;
use vistir::imgproc::warp::{Interpolation, warp_perspective_u8};

fn resize(c: &mut Criterion) {
    let (sw, sh, dw, dh) = (640, 512, 1024, 819);
    let src = blurred_noise(sw, sh, 2024);
    let mut group = c.benchmark_group("resize_cubic_u8_640x512_to_1024x819");
    group.sample_size(20);
    group.bench_function("vistir_1thread", |b| {
        b.iter(|| resize_cubic_u8(black_box(&src), dw, dh).expect("valid input"))
    });
    #[cfg(feature = "oracle-opencv")]
    {
        use opencv::core::{Mat, Size, set_num_threads};
        use opencv::imgproc::INTER_CUBIC;
        use opencv::prelude::*;
        let cv_src = Mat::new_rows_cols_with_data(sh as i32, sw as i32, src.data()).expect("Mat");
        let mut cv_dst = Mat::default();
        let size = Size::new(dw as i32, dh as i32);
        opencv::imgproc::resize(&cv_src, &mut cv_dst, size, 0.0, 0.0, INTER_CUBIC)
            .expect("OpenCV resize");
        let ours = resize_cubic_u8(&src, dw, dh).expect("valid input");
        assert_eq!(
            cv_dst.data_typed::<u8>().expect("u8"),
            ours.data(),
            "vistir and OpenCV disagree"
        );
        for threads in [1, 2] {
            set_num_threads(threads).expect("set_num_threads");
            group.bench_function(format!("opencv_{threads}thread"), |b| {
                b.iter(|| {
                    opencv::imgproc::resize(&cv_src, &mut cv_dst, size, 0.0, 0.0, INTER_CUBIC)
                        .expect("OpenCV resize")
                })
            });
        }
    }
    group.finish();
}

fn warp(c: &mut Criterion) {
    const SIDE: usize = 1024;
    let src = blurred_noise(SIDE, SIDE, 2024);
    let (s, centre, shift) = (1.25, SIDE as f64 / 2.0, 0.3);
    let t = centre - s * centre + shift;
    let dst_from_src = Matrix3::new(s, 0.0, t, 0.0, s, t, 0.0, 0.0, 1.0);
    let mut group = c.benchmark_group("warp_perspective_u8_1024x1024_linear");
    group.sample_size(20);
    group.bench_function("vistir_1thread", |b| {
        b.iter(|| {
            warp_perspective_u8(
                black_box(&src),
                &dst_from_src,
                SIDE,
                SIDE,
                Interpolation::Linear,
                0,
            )
            .expect("valid input")
        })
    });
    #[cfg(feature = "oracle-opencv")]
    {
        use opencv::core::{BORDER_CONSTANT, Mat, Scalar, Size, set_num_threads};
        use opencv::imgproc::INTER_LINEAR;
        use opencv::prelude::*;
        let cv_src =
            Mat::new_rows_cols_with_data(SIDE as i32, SIDE as i32, src.data()).expect("Mat");
        let rows: Vec<f64> = (0..3)
            .flat_map(|r| (0..3).map(move |c| dst_from_src[(r, c)]))
            .collect();
        let cv_m = Mat::new_rows_cols_with_data(3, 3, &rows).expect("Mat");
        let size = Size::new(SIDE as i32, SIDE as i32);
        let mut cv_dst = Mat::default();
        let cv_warp = |dst: &mut Mat| {
            opencv::imgproc::warp_perspective(
                &cv_src,
                dst,
                &cv_m,
                size,
                INTER_LINEAR,
                BORDER_CONSTANT,
                Scalar::all(0.0),
            )
            .expect("OpenCV warp")
        };
        cv_warp(&mut cv_dst);
        let ours = warp_perspective_u8(&src, &dst_from_src, SIDE, SIDE, Interpolation::Linear, 0)
            .expect("valid input");
        assert_eq!(
            cv_dst.data_typed::<u8>().expect("u8"),
            ours.data(),
            "vistir and OpenCV disagree"
        );
        for threads in [1, 2] {
            set_num_threads(threads).expect("set_num_threads");
            group.bench_function(format!("opencv_{threads}thread"), |b| {
                b.iter(|| cv_warp(&mut cv_dst))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, resize, warp);
criterion_main!(benches);
