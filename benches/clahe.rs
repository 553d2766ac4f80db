//! CLAHE on a 1024×1024 8-bit image of Gaussian-blurred uniform noise (ChaCha8 seed 2024, blurred
//! by the separable binomial kernel [1 4 6 4 1]/16, replicated borders), clip 2.0, 8×8 tiles:
//! vistir (single-threaded) and, with `--features oracle-opencv`, OpenCV 4.6 on the same image in
//! the same process with 1 and with 2 threads (the SPECS §12 anchor: 3.40 / 1.71 ms).
//!
//! Run with `cargo bench --features oracle-opencv --bench clahe`.

mod common;

use common::blurred_noise;
use criterion::{Criterion, criterion_group, criterion_main};
use vistir::imgproc::GrayU8;
use vistir::imgproc::clahe::{ClaheParams, clahe_u8};

const SIDE: usize = 1024;

fn clahe(c: &mut Criterion) {
    let src = blurred_noise(SIDE, SIDE, 2024);
    let params = ClaheParams {
        clip_limit: 2.0,
        tiles_x: 8,
        tiles_y: 8,
    };
    let mut group = c.benchmark_group("clahe_u8_1024x1024_clip2_8x8");
    group.sample_size(20);
    let mut dst = GrayU8::new(SIDE, SIDE);
    group.bench_function("vistir_1thread", |b| {
        b.iter(|| clahe_u8(&src, &params, &mut dst).expect("valid input"))
    });
    #[cfg(feature = "oracle-opencv")]
    {
        use opencv::core::{Mat, Size, set_num_threads};
        use opencv::prelude::*;
        let cv_src =
            Mat::new_rows_cols_with_data(SIDE as i32, SIDE as i32, src.data()).expect("Mat");
        let mut cv_clahe = opencv::imgproc::create_clahe(2.0, Size::new(8, 8)).expect("CLAHE");
        let mut cv_dst = Mat::default();
        cv_clahe.apply(&cv_src, &mut cv_dst).expect("OpenCV CLAHE");
        clahe_u8(&src, &params, &mut dst).expect("valid input");
        assert_eq!(
            cv_dst.data_typed::<u8>().expect("u8"),
            dst.data(),
            "vistir and OpenCV disagree"
        );
        for threads in [1, 2] {
            set_num_threads(threads).expect("set_num_threads");
            group.bench_function(format!("opencv_{threads}thread"), |b| {
                b.iter(|| cv_clahe.apply(&cv_src, &mut cv_dst).expect("OpenCV CLAHE"))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, clahe);
criterion_main!(benches);
