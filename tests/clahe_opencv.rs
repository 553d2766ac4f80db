//! Differential tests of `vistir::imgproc::clahe` against OpenCV 4.6's CLAHE
//! (`cv::createCLAHE(clip, Size(tiles_x, tiles_y))->apply`), through the `opencv` crate.
//!
//! Parity target: bit-exact, [`CLAHE_MAX_DIFF_LSB`] = 0 on every pixel of every case. Inputs are
//! deterministic: a fixed-seed proptest runner draws the case (size, grid, clip limit, content
//! kind, content seed) and ChaCha8 draws the pixels from the content seed.
//!
//! Needs `--features oracle-opencv` (CI enables it); without it the only test here checks that CI
//! did not forget the feature.

/// Largest allowed difference between vistir's and OpenCV's output: bit-exact with OpenCV 4.6.
mod common;

#[cfg(feature = "oracle-opencv")]
const CLAHE_MAX_DIFF_LSB: u32 = 0;

#[cfg(not(feature = "oracle-opencv"))]
#[test]
fn opencv_oracle_is_enabled_in_ci() {
    common::opencv_oracle_missing("CLAHE");
}

#[cfg(feature = "oracle-opencv")]
mod oracle {
    use super::CLAHE_MAX_DIFF_LSB;
    use opencv::core::{Mat, Size};
    use opencv::prelude::*;
    use proptest::prelude::*;
    use proptest::test_runner::TestCaseError;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use vistir::imgproc::clahe::{ClaheParams, clahe_u8, clahe_u16};
    use vistir::imgproc::{Gray, GrayU8, GrayU16};

    /// What the image shows.
    #[derive(Clone, Copy, Debug)]
    enum Content {
        /// Independent uniform samples over the full range.
        Noise,
        /// A linear ramp in a random direction, plus a little noise.
        Gradient,
        /// One value everywhere.
        Constant,
        /// Near-black background (0–3) with one bright Gaussian blob: the space-background case.
        DarkWithBlob,
        /// Uniform samples over a narrow band (a thermal scene in a 16-bit container).
        NarrowBand,
    }

    fn content() -> impl Strategy<Value = Content> {
        prop_oneof![
            Just(Content::Noise),
            Just(Content::Gradient),
            Just(Content::Constant),
            Just(Content::DarkWithBlob),
            Just(Content::NarrowBand),
        ]
    }

    /// Sizes from 1 up to `max`, biased to tiny ones (1×1, smaller than the grid).
    fn side(max: usize) -> impl Strategy<Value = usize> {
        prop_oneof![1 => 1..=4usize, 1 => 5..=20usize, 3 => 1..=max]
    }

    /// Clip limits: off (≤ 0), tiny (clip of 1), 1, 2, OpenCV's 40, huge (past `int` in OpenCV's
    /// cast), and random.
    fn clip_limit() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(0.0),
            Just(-1.0),
            Just(1e-3),
            Just(1.0),
            Just(2.0),
            Just(40.0),
            Just(1e9),
            Just(1e300),
            Just(f64::INFINITY),
            0.0..100.0f64,
        ]
    }

    fn image(width: usize, height: usize, kind: Content, max: u32, seed: u64) -> Vec<u32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let maxf = max as f64;
        let (gx, gy) = (
            rng.random_range(-1.0..1.0f64),
            rng.random_range(-1.0..1.0f64),
        );
        let level = rng.random_range(0..=max);
        let (band_lo, band_w) = (rng.random_range(0..=max - max / 8), max / 8);
        let (cx, cy) = (
            rng.random_range(0.0..width as f64),
            rng.random_range(0.0..height as f64),
        );
        let sigma = rng.random_range(1.0..(width.max(height) as f64 / 4.0).max(1.5));
        let peak = rng.random_range(maxf / 4.0..=maxf);
        let span = (width + height) as f64;
        (0..width * height)
            .map(|i| {
                let (x, y) = ((i % width) as f64, (i / width) as f64);
                let v = match kind {
                    Content::Noise => rng.random_range(0..=max) as f64,
                    Content::Gradient => {
                        maxf * (0.5 + 0.5 * (gx * x + gy * y) / span) + rng.random_range(-2.0..2.0)
                    }
                    Content::Constant => level as f64,
                    Content::DarkWithBlob => {
                        let r2 = ((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * sigma * sigma);
                        rng.random_range(0..=3) as f64 + peak * (-r2).exp()
                    }
                    Content::NarrowBand => (band_lo + rng.random_range(0..=band_w)) as f64,
                };
                v.round().clamp(0.0, maxf) as u32
            })
            .collect()
    }

    #[derive(Clone, Debug)]
    struct Case {
        width: usize,
        height: usize,
        params: ClaheParams,
        kind: Content,
        seed: u64,
    }

    fn case(max_side: usize) -> impl Strategy<Value = Case> {
        (
            side(max_side),
            side(max_side),
            1..=16usize,
            1..=16usize,
            clip_limit(),
            content(),
            any::<u64>(),
        )
            .prop_map(
                |(width, height, tiles_x, tiles_y, clip_limit, kind, seed)| Case {
                    width,
                    height,
                    params: ClaheParams {
                        clip_limit,
                        tiles_x,
                        tiles_y,
                    },
                    kind,
                    seed,
                },
            )
    }

    /// OpenCV's CLAHE of a row-major single-channel image (`T` = u8 or u16).
    fn opencv_clahe<T: opencv::core::DataType + Copy>(
        width: usize,
        height: usize,
        data: &[T],
        params: &ClaheParams,
    ) -> opencv::Result<Vec<T>> {
        let src = Mat::new_rows_cols_with_data(height as i32, width as i32, data)?;
        let grid = Size::new(params.tiles_x as i32, params.tiles_y as i32);
        let mut clahe = opencv::imgproc::create_clahe(params.clip_limit, grid)?;
        let mut dst = Mat::default();
        clahe.apply(&src, &mut dst)?;
        Ok(dst.data_typed::<T>()?.to_vec())
    }

    /// Fails with the case and the first differing pixel unless `ours` and `theirs` agree within
    /// [`CLAHE_MAX_DIFF_LSB`] everywhere.
    fn compare<T: Copy + Default + Into<u32> + std::fmt::Debug>(
        case: &Case,
        ours: &Gray<T>,
        theirs: &[T],
    ) -> Result<(), TestCaseError> {
        prop_assert_eq!(
            ours.data().len(),
            theirs.len(),
            "output sizes differ in {:?}",
            case
        );
        let differs = |(a, b): (&T, &T)| (*a).into().abs_diff((*b).into()) > CLAHE_MAX_DIFF_LSB;
        let n_diff = ours
            .data()
            .iter()
            .zip(theirs)
            .filter(|&p| differs(p))
            .count();
        if let Some(i) = ours.data().iter().zip(theirs).position(differs) {
            let (x, y) = (i % case.width, i / case.width);
            return Err(TestCaseError::fail(format!(
                "{}×{} image, grid {}×{}, clip {:e}, {:?} (seed {}): {n_diff} pixels differ; first at \
                 (x {x}, y {y}): vistir {:?}, OpenCV {:?}",
                case.width,
                case.height,
                case.params.tiles_x,
                case.params.tiles_y,
                case.params.clip_limit,
                case.kind,
                case.seed,
                ours.data()[i],
                theirs[i],
            )));
        }
        Ok(())
    }

    /// 600 random 8-bit cases from 1×1 to 300×300, grids 1–16 each way: zero differing pixels.
    #[test]
    fn clahe_u8_is_bit_exact_with_opencv() {
        super::common::seeded_runner(600, 0xC1)
            .run(&case(300), |case| {
                let data: Vec<u8> = image(case.width, case.height, case.kind, 255, case.seed)
                    .into_iter()
                    .map(|v| v as u8)
                    .collect();
                let src = GrayU8::from_vec(case.width, case.height, data, "case").expect("sized");
                let theirs = opencv_clahe(case.width, case.height, src.data(), &case.params)
                    .expect("OpenCV CLAHE");
                let mut ours = GrayU8::new(0, 0);
                clahe_u8(&src, &case.params, &mut ours).expect("vistir CLAHE");
                compare(&case, &ours, &theirs)
            })
            .unwrap();
    }

    /// 150 random 16-bit cases (65536 bins) up to 160×160: zero differing pixels.
    #[test]
    fn clahe_u16_is_bit_exact_with_opencv() {
        super::common::seeded_runner(150, 0xC2)
            .run(&case(160), |case| {
                let data: Vec<u16> = image(case.width, case.height, case.kind, 65535, case.seed)
                    .into_iter()
                    .map(|v| v as u16)
                    .collect();
                let src = GrayU16::from_vec(case.width, case.height, data, "case").expect("sized");
                let theirs = opencv_clahe(case.width, case.height, src.data(), &case.params)
                    .expect("OpenCV CLAHE");
                let mut ours = GrayU16::new(0, 0);
                clahe_u16(&src, &case.params, &mut ours).expect("vistir CLAHE");
                compare(&case, &ours, &theirs)
            })
            .unwrap();
    }

    /// A `dst` of the wrong size is resized, one of the right size is reused; both give OpenCV's
    /// result with the default parameters on an image the default grid does not divide.
    #[test]
    fn defaults_and_dst_reuse_match_opencv() {
        let (width, height) = (203, 117);
        let data: Vec<u8> = image(width, height, Content::DarkWithBlob, 255, 5)
            .into_iter()
            .map(|v| v as u8)
            .collect();
        let src = GrayU8::from_vec(width, height, data, "case").expect("sized");
        let params = ClaheParams::default();
        let theirs = opencv_clahe(width, height, src.data(), &params).expect("OpenCV CLAHE");
        let mut dst = GrayU8::new(3, 3);
        clahe_u8(&src, &params, &mut dst).expect("vistir CLAHE");
        assert_eq!(dst.data(), &theirs[..]);
        clahe_u8(&src, &params, &mut dst).expect("vistir CLAHE");
        assert_eq!(dst.data(), &theirs[..]);
    }
}
