//! Differential tests of `vistir::imgproc::{resize, warp}` against OpenCV 4.6 through the
//! `opencv` crate: `cv::resize(…, INTER_CUBIC)` and
//! `cv::warpPerspective(…, INTER_NEAREST | INTER_LINEAR | INTER_CUBIC, BORDER_CONSTANT, value)`.
//!
//! Parity target for `u8`: every pixel within [`U8_MAX_DIFF_LSB`] (the bound), and the
//! number of ±1 pixels summed over all cases at most [`U8_OFF_BY_ONE_BUDGET`], which is what was
//! measured (0: bit-exact). For `f32`: `|Δ| ≤ F32_REL_TOL · max(1, |OpenCV|)` per pixel, with the
//! measured value (0: bit-exact; the kernels reproduce OpenCV's operation order, see the module
//! docs of `resize` and `warp`). Each test prints the counts it measured.
//!
//! Inputs are deterministic: a fixed-seed proptest runner draws the case and ChaCha8 draws the
//! pixels from the case's seed. Needs `--features oracle-opencv` (CI enables it); without it the
//! only test here checks that CI did not forget the feature.
// The ±1-pixel budget is 0 as measured; `<= budget` stays written so a future budget reads
// the same way.
#![allow(clippy::absurd_extreme_comparisons)]

/// Largest allowed |vistir − OpenCV| on any `u8` pixel (the bound).
mod common;

#[cfg(feature = "oracle-opencv")]
const U8_MAX_DIFF_LSB: u32 = 1;
/// Largest allowed number of ±1 `u8` pixels over all cases of one test: measured 0 (bit-exact).
#[cfg(feature = "oracle-opencv")]
const U8_OFF_BY_ONE_BUDGET: usize = 0;
/// Relative `f32` tolerance: measured 0 (bit-exact with OpenCV's operation order).
#[cfg(feature = "oracle-opencv")]
const F32_REL_TOL: f32 = 0.0;

#[cfg(not(feature = "oracle-opencv"))]
#[test]
fn opencv_oracle_is_enabled_in_ci() {
    common::opencv_oracle_missing("resize/warp");
}

#[cfg(feature = "oracle-opencv")]
mod oracle {
    use super::{F32_REL_TOL, U8_MAX_DIFF_LSB, U8_OFF_BY_ONE_BUDGET};
    use nalgebra::Matrix3;
    use opencv::core::{BORDER_CONSTANT, Mat, Scalar, Size};
    use opencv::imgproc::{INTER_CUBIC, INTER_LINEAR, INTER_NEAREST};
    use opencv::prelude::*;
    use proptest::prelude::*;
    use proptest::test_runner::TestCaseError;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::cell::Cell;
    use vistir::imgproc::resize::{resize_cubic_f32, resize_cubic_u8};
    use vistir::imgproc::warp::{Interpolation, warp_perspective_f32, warp_perspective_u8};
    use vistir::imgproc::{Gray, GrayF32, GrayU8};

    /// What one test measured over all its cases.
    #[derive(Default)]
    struct Tally {
        cases: Cell<usize>,
        pixels: Cell<usize>,
        /// `u8`: pixels off by one; `f32`: pixels that differ at all.
        differing: Cell<usize>,
        max_rel: Cell<f32>,
    }

    impl Tally {
        fn add(&self, pixels: usize, differing: usize, rel: f32) {
            self.cases.set(self.cases.get() + 1);
            self.pixels.set(self.pixels.get() + pixels);
            self.differing.set(self.differing.get() + differing);
            self.max_rel.set(self.max_rel.get().max(rel));
        }

        fn report(&self, what: &str) {
            eprintln!(
                "{what}: {} cases, {} pixels compared, {} differ (max relative {:e})",
                self.cases.get(),
                self.pixels.get(),
                self.differing.get(),
                self.max_rel.get()
            );
        }
    }

    /// What the image shows.
    #[derive(Clone, Copy, Debug)]
    enum Content {
        /// Independent uniform samples over the full range (overshoot and saturation everywhere).
        Noise,
        /// A smooth ramp in a random direction plus a little noise.
        Gradient,
        /// Near-black background with one bright Gaussian blob: the space-background case.
        DarkWithBlob,
        /// 0/255 checkerboard of random cell size: the worst case for cubic overshoot.
        Checker,
        /// One value everywhere.
        Constant,
    }

    fn content() -> impl Strategy<Value = Content> {
        prop_oneof![
            3 => Just(Content::Noise),
            2 => Just(Content::Gradient),
            2 => Just(Content::DarkWithBlob),
            1 => Just(Content::Checker),
            1 => Just(Content::Constant),
        ]
    }

    fn image(width: usize, height: usize, kind: Content, seed: u64) -> GrayU8 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (gx, gy) = (
            rng.random_range(-1.0..1.0f64),
            rng.random_range(-1.0..1.0f64),
        );
        let level = rng.random_range(0..=255u8);
        let cell = rng.random_range(1..=8usize);
        let (cx, cy) = (
            rng.random_range(0.0..width as f64),
            rng.random_range(0.0..height as f64),
        );
        let sigma = rng.random_range(1.0..(width.max(height) as f64 / 4.0).max(1.5));
        let span = (width + height) as f64;
        Gray::from_fn(width, height, |x, y| {
            let (xf, yf) = (x as f64, y as f64);
            let v = match kind {
                Content::Noise => rng.random_range(0..=255) as f64,
                Content::Gradient => {
                    127.5 + 127.5 * (gx * xf + gy * yf) / span + rng.random_range(-2.0..2.0)
                }
                Content::DarkWithBlob => {
                    let r2 = ((xf - cx).powi(2) + (yf - cy).powi(2)) / (2.0 * sigma * sigma);
                    rng.random_range(0..=3) as f64 + 250.0 * (-r2).exp()
                }
                Content::Checker => 255.0 * (((x / cell) + (y / cell)) % 2) as f64,
                Content::Constant => level as f64,
            };
            v.round().clamp(0.0, 255.0) as u8
        })
    }

    /// An `f32` image in the sample scale of 8-bit data, with fractional values.
    fn image_f32(width: usize, height: usize, kind: Content, seed: u64) -> GrayF32 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xF32);
        image(width, height, kind, seed).map(|v| v as f32 + rng.random_range(-0.5..0.5f32))
    }

    fn to_mat<T: opencv::core::DataType + Copy + Default>(img: &Gray<T>) -> opencv::Result<Mat> {
        Mat::new_rows_cols_with_data(img.height() as i32, img.width() as i32, img.data())?
            .try_clone()
    }

    fn from_mat<T: opencv::core::DataType + Copy + Default>(mat: &Mat) -> opencv::Result<Gray<T>> {
        let data = mat.data_typed::<T>()?.to_vec();
        Ok(Gray::from_vec(
            mat.cols() as usize,
            mat.rows() as usize,
            data,
            "OpenCV output",
        )
        .expect("sized"))
    }

    fn opencv_resize<T: opencv::core::DataType + Copy + Default>(
        src: &Gray<T>,
        width: usize,
        height: usize,
    ) -> opencv::Result<Gray<T>> {
        let mut dst = Mat::default();
        opencv::imgproc::resize(
            &to_mat(src)?,
            &mut dst,
            Size::new(width as i32, height as i32),
            0.0,
            0.0,
            INTER_CUBIC,
        )?;
        from_mat(&dst)
    }

    fn opencv_warp<T: opencv::core::DataType + Copy + Default>(
        src: &Gray<T>,
        dst_from_src: &Matrix3<f64>,
        width: usize,
        height: usize,
        interpolation: Interpolation,
        border: f64,
    ) -> opencv::Result<Gray<T>> {
        let rows: Vec<f64> = (0..3)
            .flat_map(|r| (0..3).map(move |c| dst_from_src[(r, c)]))
            .collect();
        let m = Mat::new_rows_cols_with_data(3, 3, &rows)?.try_clone()?;
        let flag = match interpolation {
            Interpolation::Nearest => INTER_NEAREST,
            Interpolation::Linear => INTER_LINEAR,
            Interpolation::Cubic => INTER_CUBIC,
        };
        let mut dst = Mat::default();
        opencv::imgproc::warp_perspective(
            &to_mat(src)?,
            &mut dst,
            &m,
            Size::new(width as i32, height as i32),
            flag,
            BORDER_CONSTANT,
            Scalar::all(border),
        )?;
        from_mat(&dst)
    }

    /// Per-pixel `u8` comparison: fails on the first pixel off by more than [`U8_MAX_DIFF_LSB`],
    /// naming the case; returns the number of ±1 pixels.
    fn compare_u8(
        case: &dyn std::fmt::Debug,
        ours: &GrayU8,
        theirs: &GrayU8,
    ) -> Result<usize, TestCaseError> {
        prop_assert_eq!(
            ours.size(),
            theirs.size(),
            "output sizes differ in {:?}",
            case
        );
        let diff = |(a, b): (&u8, &u8)| a.abs_diff(*b) as u32;
        let pairs = || ours.data().iter().zip(theirs.data());
        let off_by_one = pairs().filter(|&p| diff(p) == 1).count();
        if let Some(i) = pairs().position(|p| diff(p) > U8_MAX_DIFF_LSB) {
            let n_bad = pairs().filter(|&p| diff(p) > U8_MAX_DIFF_LSB).count();
            let (x, y) = (i % ours.width(), i / ours.width());
            return Err(TestCaseError::fail(format!(
                "{case:?}: {n_bad} pixels off by more than {U8_MAX_DIFF_LSB}; \
                 first at (x {x}, y {y}): \
                 vistir {}, OpenCV {}",
                ours.data()[i],
                theirs.data()[i],
            )));
        }
        Ok(off_by_one)
    }

    /// Per-pixel `f32` comparison within [`F32_REL_TOL`]; returns (differing pixels, max relative
    /// difference).
    fn compare_f32(
        case: &dyn std::fmt::Debug,
        ours: &GrayF32,
        theirs: &GrayF32,
    ) -> Result<(usize, f32), TestCaseError> {
        prop_assert_eq!(
            ours.size(),
            theirs.size(),
            "output sizes differ in {:?}",
            case
        );
        let rel = |(a, b): (&f32, &f32)| (a - b).abs() / b.abs().max(1.0);
        let pairs = || ours.data().iter().zip(theirs.data());
        let differing = pairs().filter(|&(a, b)| a != b).count();
        let max_rel = pairs().map(rel).fold(0.0f32, f32::max);
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN counts as a failure
        if let Some(i) = pairs().position(|p| !(rel(p) <= F32_REL_TOL)) {
            let (x, y) = (i % ours.width(), i / ours.width());
            return Err(TestCaseError::fail(format!(
                "{case:?}: {differing} pixels differ, max relative {max_rel:e} > {F32_REL_TOL:e}; \
                 first at \
                 (x {x}, y {y}): vistir {:?}, OpenCV {:?}",
                ours.data()[i],
                theirs.data()[i],
            )));
        }
        Ok((differing, max_rel))
    }

    // ---------------------------------------------------------------- resize

    #[derive(Clone, Debug)]
    struct ResizeCase {
        src: (usize, usize),
        dst: (usize, usize),
        kind: Content,
        seed: u64,
    }

    /// Sides 1…`max`, biased to tiny ones (smaller than the 4-tap kernel).
    fn side(max: usize) -> impl Strategy<Value = usize> {
        prop_oneof![1 => 1..=4usize, 1 => 5..=40usize, 3 => 1..=max]
    }

    /// A target side: the source side times a random non-integer factor (down to 0.1, up to 4),
    /// an exact integer factor, or an unrelated side; at most 1000.
    fn target_side(src: usize) -> impl Strategy<Value = usize> {
        prop_oneof![
            3 => (0.1..4.0f64)
                .prop_map(move |f| ((src as f64 * f).round() as usize).clamp(1, 1000)),
            1 => prop_oneof![Just(2usize), Just(3), Just(4)].prop_map(move |k| (src * k).min(1000)),
            1 => prop_oneof![Just(2usize), Just(3), Just(4)].prop_map(move |k| (src / k).max(1)),
            1 => 1..=600usize,
        ]
    }

    fn resize_case(max_side: usize) -> impl Strategy<Value = ResizeCase> {
        (side(max_side), side(max_side), content(), any::<u64>()).prop_flat_map(
            |(w, h, kind, seed)| {
                (target_side(w), target_side(h)).prop_map(move |dst| ResizeCase {
                    src: (w, h),
                    dst,
                    kind,
                    seed,
                })
            },
        )
    }

    fn check_resize_u8(case: &ResizeCase) -> Result<usize, TestCaseError> {
        let src = image(case.src.0, case.src.1, case.kind, case.seed);
        let theirs = opencv_resize(&src, case.dst.0, case.dst.1).expect("OpenCV resize");
        let ours = resize_cubic_u8(&src, case.dst.0, case.dst.1).expect("vistir resize");
        compare_u8(case, &ours, &theirs)
    }

    /// 600 random 8-bit cases, 1×1…400×400, down and up, non-integer and integer factors.
    #[test]
    fn resize_cubic_u8_matches_opencv() {
        let tally = Tally::default();
        super::common::seeded_runner(600, 0x52)
            .run(&resize_case(400), |case| {
                let off_by_one = check_resize_u8(&case)?;
                tally.add(case.dst.0 * case.dst.1, off_by_one, 0.0);
                Ok(())
            })
            .unwrap();
        tally.report("resize_cubic_u8 (differing = off by one)");
        assert!(
            tally.differing.get() <= U8_OFF_BY_ONE_BUDGET,
            "{} ±1 pixels",
            tally.differing.get()
        );
    }

    /// The paper's VIS/TIR case, 640×512 → 1024×819, on four content kinds.
    #[test]
    fn resize_cubic_u8_matches_opencv_on_the_paper_case() {
        let tally = Tally::default();
        for (i, kind) in [
            Content::Noise,
            Content::Gradient,
            Content::DarkWithBlob,
            Content::Checker,
        ]
        .into_iter()
        .enumerate()
        {
            let case = ResizeCase {
                src: (640, 512),
                dst: (1024, 819),
                kind,
                seed: i as u64,
            };
            tally.add(1024 * 819, check_resize_u8(&case).unwrap(), 0.0);
        }
        tally.report("resize_cubic_u8 640×512 → 1024×819 (differing = off by one)");
        assert!(tally.differing.get() <= U8_OFF_BY_ONE_BUDGET);
    }

    /// 150 random `f32` cases up to 300×300.
    #[test]
    fn resize_cubic_f32_matches_opencv() {
        let tally = Tally::default();
        super::common::seeded_runner(150, 0x53)
            .run(&resize_case(300), |case| {
                let src = image_f32(case.src.0, case.src.1, case.kind, case.seed);
                let theirs = opencv_resize(&src, case.dst.0, case.dst.1).expect("OpenCV resize");
                let ours = resize_cubic_f32(&src, case.dst.0, case.dst.1).expect("vistir resize");
                let (n, rel) = compare_f32(&case, &ours, &theirs)?;
                tally.add(case.dst.0 * case.dst.1, n, rel);
                Ok(())
            })
            .unwrap();
        tally.report("resize_cubic_f32");
    }

    // ------------------------------------------------------------------ warp

    /// The family a homography is drawn from.
    #[derive(Clone, Copy, Debug)]
    enum Family {
        /// Identity plus small perturbations (sub-pixel shifts, 1e-3 linear, 1e-6 perspective).
        NearIdentity,
        /// Scale about the image centre plus a shift: the TIR→VIS registration case.
        ScaleShift,
        /// Rotation, anisotropic scale, shift and a perspective row of up to 1e-3/side.
        MildPerspective,
        /// An integer or half-integer shift: every map coordinate on a fraction-table tie.
        GridShift,
        /// A strong perspective row whose horizon (`W = 0`) crosses the image, so that map
        /// coordinates run to ±∞ and hit OpenCV's `i32` clamp and `i16` saturation.
        PastTheHorizon,
    }

    #[derive(Clone, Debug)]
    struct WarpCase {
        src: (usize, usize),
        dst: (usize, usize),
        #[allow(dead_code)] // shown in failure messages
        family: Family,
        interpolation: Interpolation,
        border: u8,
        kind: Content,
        seed: u64,
        /// `dst_from_src`, row by row (nalgebra's `Debug` would print it column by column).
        dst_from_src_rows: [[f64; 3]; 3],
    }

    impl WarpCase {
        fn dst_from_src(&self) -> Matrix3<f64> {
            Matrix3::from_fn(|r, c| self.dst_from_src_rows[r][c])
        }
    }

    fn homography(family: Family, (w, h): (usize, usize), rng: &mut ChaCha8Rng) -> Matrix3<f64> {
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        let side = w.max(h) as f64;
        match family {
            Family::NearIdentity => {
                let e = |rng: &mut ChaCha8Rng, s: f64| rng.random_range(-s..s);
                Matrix3::new(
                    1.0 + e(rng, 1e-3),
                    e(rng, 1e-3),
                    e(rng, 3.0),
                    e(rng, 1e-3),
                    1.0 + e(rng, 1e-3),
                    e(rng, 3.0),
                    e(rng, 1e-6),
                    e(rng, 1e-6),
                    1.0,
                )
            }
            Family::ScaleShift => {
                let s = rng.random_range(0.5..2.0);
                let (tx, ty) = (rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
                Matrix3::new(
                    s,
                    0.0,
                    cx - s * cx + tx,
                    0.0,
                    s,
                    cy - s * cy + ty,
                    0.0,
                    0.0,
                    1.0,
                )
            }
            Family::MildPerspective => {
                let a = rng.random_range(-0.3..0.3f64);
                let (sx, sy) = (rng.random_range(0.7..1.4), rng.random_range(0.7..1.4));
                let (tx, ty) = (
                    rng.random_range(-0.2..0.2) * side,
                    rng.random_range(-0.2..0.2) * side,
                );
                let (p, q) = (
                    rng.random_range(-1e-3..1e-3) / side,
                    rng.random_range(-1e-3..1e-3) / side,
                );
                let to_centre = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
                let back = Matrix3::new(1.0, 0.0, cx + tx, 0.0, 1.0, cy + ty, 0.0, 0.0, 1.0);
                let linear = Matrix3::new(
                    sx * a.cos(),
                    -sy * a.sin(),
                    0.0,
                    sx * a.sin(),
                    sy * a.cos(),
                    0.0,
                    p,
                    q,
                    1.0,
                );
                back * linear * to_centre
            }
            Family::GridShift => {
                let step = |rng: &mut ChaCha8Rng| rng.random_range(-8..=8) as f64 * 0.5;
                Matrix3::new(1.0, 0.0, step(rng), 0.0, 1.0, step(rng), 0.0, 0.0, 1.0)
            }
            Family::PastTheHorizon => {
                let (p, q) = (
                    rng.random_range(-4.0..4.0) / side,
                    rng.random_range(-4.0..4.0) / side,
                );
                Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, p, q, 1.0 - p * cx - q * cy)
            }
        }
    }

    fn family() -> impl Strategy<Value = Family> {
        prop_oneof![
            2 => Just(Family::NearIdentity),
            3 => Just(Family::ScaleShift),
            3 => Just(Family::MildPerspective),
            1 => Just(Family::GridShift),
            1 => Just(Family::PastTheHorizon),
        ]
    }

    fn interpolation() -> impl Strategy<Value = Interpolation> {
        prop_oneof![
            Just(Interpolation::Nearest),
            Just(Interpolation::Linear),
            Just(Interpolation::Cubic)
        ]
    }

    /// A destination side: the source side, 1.25 times it (the TIR→VIS zoom) or unrelated.
    fn dst_side(src: usize) -> impl Strategy<Value = usize> {
        let zoomed = (src as f64 * 1.25).round() as usize;
        prop_oneof![3 => Just(src), 1 => Just(zoomed), 1 => 1..=300usize]
    }

    fn warp_case(max_side: usize) -> impl Strategy<Value = WarpCase> {
        let sizes = (side(max_side), side(max_side));
        let rest = (
            family(),
            interpolation(),
            any::<u8>(),
            content(),
            any::<u64>(),
        );
        (sizes, rest).prop_flat_map(|((w, h), (family, interpolation, border, kind, seed))| {
            (dst_side(w), dst_side(h)).prop_map(move |dst| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4855);
                let m = homography(family, (w, h), &mut rng);
                let rows = std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]));
                WarpCase {
                    src: (w, h),
                    dst,
                    family,
                    interpolation,
                    border,
                    kind,
                    seed,
                    dst_from_src_rows: rows,
                }
            })
        })
    }

    /// 600 random 8-bit cases (about 200 per interpolation), 1×1…300×300.
    #[test]
    fn warp_perspective_u8_matches_opencv() {
        let tallies: [Tally; 3] = Default::default();
        super::common::seeded_runner(600, 0x57)
            .run(&warp_case(300), |case| {
                let src = image(case.src.0, case.src.1, case.kind, case.seed);
                let (w, h) = case.dst;
                let m = case.dst_from_src();
                let theirs = opencv_warp(&src, &m, w, h, case.interpolation, case.border as f64)
                    .expect("OpenCV warp");
                let ours = warp_perspective_u8(&src, &m, w, h, case.interpolation, case.border)
                    .expect("vistir warp");
                let off_by_one = compare_u8(&case, &ours, &theirs)?;
                tallies[case.interpolation as usize].add(w * h, off_by_one, 0.0);
                Ok(())
            })
            .unwrap();
        for (tally, name) in tallies.iter().zip(["nearest", "linear", "cubic"]) {
            tally.report(&format!(
                "warp_perspective_u8 {name} (differing = off by one)"
            ));
        }
        let off_by_one: usize = tallies.iter().map(|t| t.differing.get()).sum();
        assert!(off_by_one <= U8_OFF_BY_ONE_BUDGET, "{off_by_one} ±1 pixels");
    }

    /// 150 random `f32` cases up to 200×200.
    #[test]
    fn warp_perspective_f32_matches_opencv() {
        let tally = Tally::default();
        super::common::seeded_runner(150, 0x58)
            .run(&warp_case(200), |case| {
                let src = image_f32(case.src.0, case.src.1, case.kind, case.seed);
                let (w, h) = case.dst;
                let m = case.dst_from_src();
                let border = case.border as f32 + 0.25;
                let theirs = opencv_warp(&src, &m, w, h, case.interpolation, border as f64)
                    .expect("OpenCV warp");
                let ours = warp_perspective_f32(&src, &m, w, h, case.interpolation, border)
                    .expect("vistir warp");
                let (n, rel) = compare_f32(&case, &ours, &theirs)?;
                tally.add(w * h, n, rel);
                Ok(())
            })
            .unwrap();
        tally.report("warp_perspective_f32");
    }

    /// The bench's TIR→VIS-like warp at full size: 1024², scale 1.25 about the centre + 0.3 px.
    #[test]
    fn warp_perspective_u8_matches_opencv_on_the_bench_case() {
        let src = image(1024, 1024, Content::DarkWithBlob, 11);
        let (s, c) = (1.25, 512.0);
        let m = Matrix3::new(
            s,
            0.0,
            c - s * c + 0.3,
            0.0,
            s,
            c - s * c + 0.3,
            0.0,
            0.0,
            1.0,
        );
        for interpolation in [
            Interpolation::Nearest,
            Interpolation::Linear,
            Interpolation::Cubic,
        ] {
            let theirs =
                opencv_warp(&src, &m, 1024, 1024, interpolation, 0.0).expect("OpenCV warp");
            let ours =
                warp_perspective_u8(&src, &m, 1024, 1024, interpolation, 0).expect("vistir warp");
            let n = compare_u8(&interpolation, &ours, &theirs).unwrap();
            assert!(
                n <= U8_OFF_BY_ONE_BUDGET,
                "{interpolation:?}: {n} ±1 pixels"
            );
        }
    }

    /// Prints how this OpenCV was built (SIMD baseline and dispatch decide its rounding paths).
    #[test]
    fn opencv_build_is_the_expected_one() {
        let version = opencv::core::get_version_string().expect("version");
        assert!(
            version.starts_with("4.6"),
            "parity was measured against OpenCV 4.6, this is {version}"
        );
        let info = opencv::core::get_build_information().expect("build information");
        for line in info.lines().filter(|l| {
            let l = l.trim_start();
            l.starts_with("Baseline")
                || l.starts_with("Dispatched")
                || l.starts_with("requested")
                || l.contains("IPP")
        }) {
            eprintln!("{line}");
        }
    }
}
