//! Blackbody radiometry, the Gaussian blur, and the VIS and TIR sensor models against closed
//! forms and the statistics they were built to have. Every tolerance is a named constant just
//! above the value measured when it was set (quoted next to it); each test prints what it
//! measured (`cargo test --test sensor -- --nocapture`).

use vistir::imgproc::GrayF32;
use vistir::imgproc::filters::{Border, GaussianKernel, gaussian_blur};
use vistir::render::planck::{
    BandTable, SIGMA_SB, TIR_BAND_M, band_fraction, band_radiance, band_radiance_and_derivative,
    effective_temperature, spectral_radiance,
};
use vistir::sensor::{
    BloomParams, FpnParams, Map8, SensorError, TirSensor, TirSensorParams, VisSensor,
    VisSensorParams, bloom,
};

// ---------------------------------------------------------------------------------------------
// helpers

fn mean_std(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = values.into_iter().collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

/// Exact SI constants, written out again so the series below shares nothing with `planck.rs`.
const H: f64 = 6.626_070_15e-34;
const C: f64 = 299_792_458.0;
const K: f64 = 1.380_649e-23;

/// Widger & Woodall (1976): `∫_x^∞ t³/(eᵗ − 1) dt = Σₙ e^{−nx}(x³/n + 3x²/n² + 6x/n³ + 6/n⁴)`.
fn widger_woodall(x: f64) -> f64 {
    let mut sum = 0.0;
    for n in 1..200_000 {
        let n = n as f64;
        let term = (-n * x).exp()
            * (x.powi(3) / n + 3.0 * x * x / n.powi(2) + 6.0 * x / n.powi(3) + 6.0 / n.powi(4));
        sum += term;
        if term < 1e-18 * sum {
            break;
        }
    }
    sum
}

/// In-band blackbody radiance from the series, W/(m²·sr).
fn band_radiance_series(t: f64, lo: f64, hi: f64) -> f64 {
    let c2 = H * C / K;
    let k = 2.0 * K.powi(4) / (H.powi(3) * C * C);
    k * t.powi(4) * (widger_woodall(c2 / (hi * t)) - widger_woodall(c2 / (lo * t)))
}

// ---------------------------------------------------------------------------------------------
// Planck

/// Over 1 nm – 100 m the band integral is the whole of Planck's law, `σT⁴/π`, from the 3 K sky to
/// the Sun's photosphere. Measured: ≤ 6.9e-15 relative (the issue asks for 1e-6).
#[test]
fn wide_band_integral_is_stefan_boltzmann() {
    const WIDE_BAND_REL_TOL: f64 = 2e-14; // measured 6.9e-15
    let mut worst = 0.0f64;
    for t in [3.0, 10.0, 77.0, 150.0, 254.3, 300.0, 600.0, 1500.0, 5772.0] {
        let l = band_radiance(t, 1e-9, 100.0);
        let e = rel(l, SIGMA_SB * t.powi(4) / std::f64::consts::PI);
        println!("T = {t:7.1} K: L = {l:.9e} W/(m²·sr), rel err {e:.2e}");
        worst = worst.max(e);
    }
    println!("worst {worst:.2e}");
    assert!(worst < WIDE_BAND_REL_TOL, "worst {worst:.2e}");
}

/// The Gauss–Legendre band integral against the independent Widger–Woodall series, over the
/// TIR band at 100–600 K and over other bands; the fractions the renderer will use are printed.
#[test]
fn band_integral_matches_the_widger_woodall_series() {
    const SERIES_REL_TOL: f64 = 1e-14; // measured 4.0e-15 (3 K, where L ≈ 5e-154)
    let (lo, hi) = TIR_BAND_M;
    let mut cases: Vec<(f64, f64, f64)> =
        [3.0, 50.0, 100.0, 150.0, 200.0, 255.0, 300.0, 400.0, 600.0]
            .iter()
            .map(|&t| (t, lo, hi))
            .collect();
    cases.extend([
        (5772.0, 0.4e-6, 0.7e-6),
        (5772.0, 0.2e-6, 4.0e-6),
        (300.0, 3.0e-6, 5.0e-6),
        (1000.0, 1.0e-6, 100.0e-6),
    ]);
    let mut worst = 0.0f64;
    for (t, a, b) in cases {
        let l = band_radiance(t, a, b);
        let s = band_radiance_series(t, a, b);
        let e = rel(l, s);
        println!(
            "T = {t:6.0} K, {:.1}–{:.1} µm: L = {l:.9e}, series {s:.9e}, rel {e:.2e}",
            a * 1e6,
            b * 1e6
        );
        worst = worst.max(e);
    }
    println!("worst {worst:.2e}");
    let t_earth = effective_temperature(237.0);
    println!(
        "band fractions: Earth ({t_earth:.2} K) in 7.5–13.5 µm {:.5}; Sun (5772 K) in 7.5–13.5 µm {:.6}, in 0.4–0.7 µm {:.5}",
        band_fraction(t_earth, lo, hi),
        band_fraction(5772.0, lo, hi),
        band_fraction(5772.0, 0.4e-6, 0.7e-6)
    );
    assert!(worst < SERIES_REL_TOL, "worst {worst:.2e}");
    // The spectral radiance is the integrand: a narrow band is B_λ·Δλ.
    let (l0, dl) = (10e-6, 1e-9);
    let narrow = band_radiance(300.0, l0 - dl / 2.0, l0 + dl / 2.0);
    assert!(rel(narrow, spectral_radiance(l0, 300.0) * dl) < 1e-8);
}

/// dL/dT (analytic integral) against a central difference of L, 3–600 K. Measured ≤ 2.8e-11
/// relative, at 3 K, where L ∝ e⁻³⁵⁵ carries ≈ 4e-14 of round-off from its argument, which the
/// difference divides by its 1e-3 step; ≤ 8e-13 from 20 K up.
#[test]
fn band_derivative_matches_a_finite_difference() {
    const DLDT_FD_REL_TOL: f64 = 5e-11; // measured 2.8e-11 (3 K)
    let (lo, hi) = TIR_BAND_M;
    let mut worst = 0.0f64;
    for t in [3.0, 20.0, 100.0, 160.0, 200.0, 300.0, 420.0, 600.0] {
        // Five-point stencil, with a step that changes L by ≈ 1e-3 whatever T (Wien's
        // d ln L/dT ≈ (1 + c₂/(λT))/T at λ = 10 µm; 118 /K at 3 K): truncation ~1e-14,
        // round-off ~1e-12.
        let h = 1e-3 * t / (1.0 + H * C / K / (10e-6 * t));
        let l = |dt: f64| band_radiance(t + dt, lo, hi);
        let fd = (l(-2.0 * h) - 8.0 * l(-h) + 8.0 * l(h) - l(2.0 * h)) / (12.0 * h);
        let d = band_radiance_and_derivative(t, lo, hi).d_radiance_dt;
        let e = rel(d, fd);
        println!("T = {t:5.0} K: dL/dT = {d:.9e} W/(m²·sr·K), fd {fd:.9e}, rel {e:.2e}");
        worst = worst.max(e);
    }
    println!("worst {worst:.2e}");
    assert!(worst < DLDT_FD_REL_TOL, "worst {worst:.2e}");
}

/// The table against the exact integral between its nodes (3–600 K, TIR band): radiance,
/// inverse and derivative; and the exact fallback outside.
#[test]
fn band_table_forward_and_inverse_accuracy() {
    const TABLE_L_REL_TOL: f64 = 1e-9; // measured 6.6e-10
    const TABLE_T_REL_TOL: f64 = 1e-11; // measured 2.0e-12
    const TABLE_DLDT_REL_TOL: f64 = 3e-9; // measured 1.5e-9
    let (lo, hi) = TIR_BAND_M;
    let table = BandTable::new(lo, hi).unwrap();
    let (t0, t1) = table.range_k();
    assert!(rel(t0, 3.0) < 1e-12 && rel(t1, 600.0) < 1e-12);
    let (mut wl, mut wt, mut wd) = (0.0f64, 0.0f64, 0.0f64);
    let n = 7919; // prime, so the samples fall everywhere within the cells
    for i in 0..=n {
        let t = (3.0f64.ln() + (600.0f64 / 3.0).ln() * i as f64 / n as f64).exp();
        let exact = band_radiance_and_derivative(t, lo, hi);
        wl = wl.max(rel(table.radiance(t), exact.radiance_w_m2_sr));
        wt = wt.max(rel(table.temperature(exact.radiance_w_m2_sr), t));
        wd = wd.max(rel(table.d_radiance_dt(t), exact.d_radiance_dt));
    }
    println!("table over 3–600 K: L rel {wl:.2e}, T rel {wt:.2e}, dL/dT rel {wd:.2e}");
    // Outside the span: the exact integral.
    for t in [1.5, 700.0, 2000.0] {
        let l = band_radiance(t, lo, hi);
        assert!(rel(table.radiance(t), l) < 1e-15);
        let back = table.temperature(l);
        println!("outside: T = {t} K → L = {l:.3e} → {back:.9} K");
        assert!(rel(back, t) < 1e-9, "{t} → {back}");
    }
    assert_eq!(table.temperature(0.0), 0.0);
    assert!(
        BandTable::new(0.4e-6, 0.7e-6).is_err(),
        "visible light underflows at 3 K"
    );
    assert!(BandTable::with_range(0.4e-6, 0.7e-6, 300.0, 6000.0, 64).is_ok());
    assert!(wl < TABLE_L_REL_TOL, "{wl:.2e}");
    assert!(wt < TABLE_T_REL_TOL, "{wt:.2e}");
    assert!(wd < TABLE_DLDT_REL_TOL, "{wd:.2e}");
}

// ---------------------------------------------------------------------------------------------
// Blur

/// A delta spreads into the sampled, normalised Gaussian: unit sum, centred, no cross term, and
/// variance σ² per axis for σ ≥ 1 (less the ≈ 1e-3 the 4σ truncation cuts). Below 1 px the
/// sampled kernel is narrower than its σ (as OpenCV's): at σ = 0.5 its variance is
/// `2(e⁻² + 4e⁻⁸)/(1 + 2e⁻² + 2e⁻⁸) = 0.215 px² = 0.860σ²`, so there the test checks the sampled
/// kernel's own variance.
#[test]
fn blurred_delta_is_a_normalised_gaussian() {
    const BLUR_SUM_TOL: f64 = 1e-7; // measured 5.4e-8 (f32 taps)
    const BLUR_VAR_REL_TOL: f64 = 6e-4; // measured 4.9e-4 (σ = 3.7: the 4σ truncation)
    for sigma in [0.5, 1.0, 2.0, 3.7] {
        let (w, h) = (61, 57);
        let (cx, cy) = (30usize, 28usize);
        let mut src = GrayF32::new(w, h);
        src.set(cx, cy, 1.0);
        let mut dst = GrayF32::new(0, 0);
        gaussian_blur(&src, sigma, Border::Reflect101, &mut dst).unwrap();
        let (mut s, mut mx, mut my) = (0.0, 0.0, 0.0);
        for y in 0..h {
            for x in 0..w {
                let v = f64::from(dst.get(x, y));
                s += v;
                mx += v * (x as f64 - cx as f64);
                my += v * (y as f64 - cy as f64);
            }
        }
        let (mut vx, mut vy, mut cxy) = (0.0, 0.0, 0.0);
        for y in 0..h {
            for x in 0..w {
                let v = f64::from(dst.get(x, y));
                let (dx, dy) = (x as f64 - cx as f64, y as f64 - cy as f64);
                vx += v * dx * dx;
                vy += v * dy * dy;
                cxy += v * dx * dy;
            }
        }
        let k = GaussianKernel::new(sigma).unwrap();
        println!(
            "σ = {sigma}: radius {}, sum − 1 = {:.2e}, mean ({mx:.1e}, {my:.1e}), var/σ² − 1 = ({:.2e}, {:.2e}), cov {cxy:.1e}",
            k.radius(),
            s - 1.0,
            vx / (sigma * sigma) - 1.0,
            vy / (sigma * sigma) - 1.0
        );
        assert!((s - 1.0).abs() < BLUR_SUM_TOL);
        assert!(mx.abs() < 1e-6 && my.abs() < 1e-6 && cxy.abs() < 1e-6);
        let expected = if sigma < 1.0 {
            // The sampled kernel's own variance, Σ i²·e^{−i²/2σ²} / Σ e^{−i²/2σ²} over |i| ≤ r.
            let r = k.radius() as i32;
            let g = |i: i32| (-(f64::from(i * i)) / (2.0 * sigma * sigma)).exp();
            (-r..=r).map(|i| f64::from(i * i) * g(i)).sum::<f64>() / (-r..=r).map(g).sum::<f64>()
        } else {
            sigma * sigma
        };
        println!(
            "  variance rel to the expected {expected:.4}: {:.2e}",
            rel(vx, expected)
        );
        assert!(rel(vx, expected) < BLUR_VAR_REL_TOL);
        assert!(rel(vy, expected) < BLUR_VAR_REL_TOL);
    }
}

/// A constant image is unchanged with either border that makes up samples; the zero border
/// darkens the edge (light leaves), and the sum of interior content is kept by every border.
#[test]
fn blur_keeps_constants_and_sums() {
    const CONSTANT_TOL: f32 = 1e-5; // measured 0 (the f32 taps sum to 1 within ~1e-7)
    const SUM_REL_TOL: f64 = 1e-7; // measured 2.1e-8
    let c = GrayF32::filled(40, 30, 7.25);
    let mut dst = GrayF32::new(0, 0);
    for border in [Border::Reflect101, Border::Replicate] {
        gaussian_blur(&c, 1.6, border, &mut dst).unwrap();
        let worst = dst
            .data()
            .iter()
            .map(|v| (v - 7.25).abs())
            .fold(0.0, f32::max);
        println!("{border:?}: constant off by {worst:.1e}");
        assert!(worst < CONSTANT_TOL);
    }
    gaussian_blur(&c, 1.6, Border::Zero, &mut dst).unwrap();
    assert!(dst.get(0, 0) < 7.25 * 0.5 && (dst.get(20, 15) - 7.25).abs() < CONSTANT_TOL);
    // Interior content (≥ 4σ + 1 from every edge).
    let blob = GrayF32::from_fn(64, 48, |x, y| {
        if (20..44).contains(&x) && (16..32).contains(&y) {
            ((x * 7 + y * 13) % 17) as f32
        } else {
            0.0
        }
    });
    let sum = |g: &GrayF32| g.data().iter().map(|&v| f64::from(v)).sum::<f64>();
    for border in [Border::Reflect101, Border::Replicate, Border::Zero] {
        gaussian_blur(&blob, 1.5, border, &mut dst).unwrap();
        let e = rel(sum(&dst), sum(&blob));
        println!("{border:?}: interior sum rel {e:.2e}");
        assert!(e < SUM_REL_TOL);
    }
    assert!(gaussian_blur(&blob, -1.0, Border::Zero, &mut dst).is_err());
    assert!(gaussian_blur(&GrayF32::new(0, 3), 1.0, Border::Zero, &mut dst).is_err());
}

// ---------------------------------------------------------------------------------------------
// VIS

fn quiet_vis() -> VisSensorParams {
    VisSensorParams {
        read_noise_dn8: 0.0,
        ..VisSensorParams::default()
    }
}

/// Noise off: a flat field gives `round(B + (M − B)·L/L_fs)` raw and `round(255·L/L_fs)` DN;
/// sunlit MLI (260 W/(m²·sr)) lands at 166 DN; above full scale clips.
#[test]
fn vis_flat_field_is_linear_and_clips() {
    let p = quiet_vis();
    let s = VisSensor::new(p.clone(), 3).unwrap();
    let fs = p.full_scale_radiance_w_m2_sr;
    let (b, m) = (f64::from(p.black_level_raw), 65535.0);
    for (l, dn8) in [
        (0.0, 0u8),
        (41.0, 26),
        (100.0, 64),
        (260.0, 166),
        (399.0, 254),
        (400.0, 255),
    ] {
        let f = s.expose(&GrayF32::filled(8, 4, l as f32), 0).unwrap();
        let raw = (b + (m - b) * l / fs + 0.5).floor() as u16;
        println!(
            "L = {l:5.1} W/(m²·sr): raw {} (expected {raw}), 8-bit {}",
            f.raw.get(0, 0),
            f.image.get(0, 0)
        );
        assert!(f.raw.data().iter().all(|&v| v == raw));
        assert!(f.image.data().iter().all(|&v| v == dn8));
        assert_eq!(f.saturated_pixels, if l >= fs { 32 } else { 0 });
    }
    let hot = s
        .expose(&GrayF32::filled(8, 4, 2.0 * fs as f32), 0)
        .unwrap();
    assert!(
        hot.raw.data().iter().all(|&v| v == 65535) && hot.image.data().iter().all(|&v| v == 255)
    );
    assert_eq!(hot.saturated_pixels, 32);
    // A 12-bit raw: the same 8-bit image.
    let p12 = VisSensorParams {
        raw_bits: 12,
        black_level_raw: 64,
        ..quiet_vis()
    };
    let f12 = VisSensor::new(p12, 3)
        .unwrap()
        .expose(&GrayF32::filled(4, 4, 260.0), 0)
        .unwrap();
    assert_eq!(
        f12.raw.get(0, 0),
        (64.0 + 4031.0 * 0.65f64 + 0.5).floor() as u16
    );
    assert_eq!(f12.image.get(0, 0), 166);
}

/// With noise, every 8-bit pixel is its raw code mapped: `round((raw − B)/g)` clamped.
#[test]
fn vis_image_is_the_raw_mapped_to_8_bits() {
    let p = VisSensorParams {
        read_noise_dn8: 3.0,
        ..VisSensorParams::default()
    };
    let s = VisSensor::new(p.clone(), 11).unwrap();
    let ramp = GrayF32::from_fn(256, 64, |x, _| x as f32 * 1.8 - 10.0f32.min(x as f32));
    let f = s.expose(&ramp, 5).unwrap();
    let g = s.counts_per_dn8();
    let b = f64::from(p.black_level_raw);
    for (&r, &d) in f.raw.data().iter().zip(f.image.data()) {
        // The nearest integer (either one at a tie, which f32 and f64 may split differently).
        let expected = ((f64::from(r) - b) / g).clamp(0.0, 255.0);
        assert!(
            (f64::from(d) - expected).abs() <= 0.5 + 1e-4,
            "raw {r}: {d} vs {expected}"
        );
    }
}

/// Read noise on a mid-grey field has the parameter's standard deviation, in raw counts/g and in
/// 8-bit DN (where the 1/12 DN² of rounding adds in quadrature); it has zero mean.
#[test]
fn vis_read_noise_has_the_parameter_std() {
    const READ_NOISE_REL_TOL: f64 = 5e-3; // measured 1.6e-3; the estimator's own σ is 1.4e-3
    const READ_NOISE_MEAN_TOL_DN8: f64 = 0.02; // measured 0.0026; the mean's σ is 0.004
    let sigma = 2.0;
    let p = VisSensorParams {
        read_noise_dn8: sigma,
        ..VisSensorParams::default()
    };
    let s = VisSensor::new(p.clone(), 42).unwrap();
    let l = 200.0f32; // 127.5 DN
    let f = s.expose(&GrayF32::filled(512, 512, l), 9).unwrap();
    let g = s.counts_per_dn8();
    let b = f64::from(p.black_level_raw);
    let (m_raw, s_raw) = mean_std(f.raw.data().iter().map(|&r| (f64::from(r) - b) / g));
    let (m8, s8) = mean_std(f.image.data().iter().map(|&v| f64::from(v)));
    let expected8 = (sigma * sigma + 1.0 / 12.0).sqrt();
    println!(
        "raw: mean {m_raw:.4} DN (expected 127.5), std {s_raw:.4} DN (σ {sigma}, rel {:.2e}); 8-bit: mean {m8:.4}, std {s8:.4} (expected {expected8:.4}, rel {:.2e})",
        rel(s_raw, sigma),
        rel(s8, expected8)
    );
    assert!(rel(s_raw, sigma) < READ_NOISE_REL_TOL);
    assert!(rel(s8, expected8) < READ_NOISE_REL_TOL);
    assert!((m_raw - 127.5).abs() < READ_NOISE_MEAN_TOL_DN8);
}

/// The same (seed, frame) gives the same bits, on any number of threads; another frame or seed
/// gives uncorrelated noise.
#[test]
fn vis_noise_is_deterministic_per_frame() {
    const FRAME_CORRELATION_TOL: f64 = 0.02; // measured 3.6e-3; σ of the estimate 4e-3
    let p = VisSensorParams {
        read_noise_dn8: 2.0,
        ..VisSensorParams::default()
    };
    let s = VisSensor::new(p, 7).unwrap();
    let field = GrayF32::filled(300, 200, 200.0);
    let a = s.expose(&field, 3).unwrap();
    assert_eq!(a, s.expose(&field, 3).unwrap());
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    assert_eq!(a, one.install(|| s.expose(&field, 3).unwrap()));
    let other_frame = s.expose(&field, 4).unwrap();
    let other_seed = VisSensor::new(s.params().clone(), 8)
        .unwrap()
        .expose(&field, 3)
        .unwrap();
    let corr = |x: &[u16], y: &[u16]| {
        let (mx, sx) = mean_std(x.iter().map(|&v| f64::from(v)));
        let (my, sy) = mean_std(y.iter().map(|&v| f64::from(v)));
        let n = x.len() as f64;
        x.iter()
            .zip(y)
            .map(|(&a, &b)| (f64::from(a) - mx) * (f64::from(b) - my))
            .sum::<f64>()
            / ((n - 1.0) * sx * sy)
    };
    let c_frame = corr(a.raw.data(), other_frame.raw.data());
    let c_seed = corr(a.raw.data(), other_seed.raw.data());
    println!("correlation with frame 4: {c_frame:.2e}; with seed 8: {c_seed:.2e}");
    assert_ne!(a.raw, other_frame.raw);
    assert_ne!(a.raw, other_seed.raw);
    assert!(c_frame.abs() < FRAME_CORRELATION_TOL && c_seed.abs() < FRAME_CORRELATION_TOL);
}

/// One pixel at 100× full scale: bloom moves `s·E` of it into the neighbourhood (out to the
/// halo's 3σ and no farther), the total is kept in float, and the sensor's raw output adds up
/// to the moved light less the source's own share, within its rounding.
#[test]
fn vis_bloom_spreads_the_clipped_excess() {
    const BLOOM_FLOAT_REL_TOL: f64 = 1e-7; // measured 2.1e-8 (f32 sums)
    const BLOOM_RAW_REL_TOL: f64 = 2e-5; // measured 6.5e-6 (raw rounding)
    let p = quiet_vis();
    let fs = p.full_scale_radiance_w_m2_sr;
    let bp = &p.bloom;
    let (w, h, cx, cy) = (257usize, 241usize, 128usize, 120usize);
    let mut scene = GrayF32::new(w, h);
    let l0 = 100.0 * fs;
    scene.set(cx, cy, l0 as f32);
    let mut out = GrayF32::new(0, 0);
    let moved = bloom(&scene, fs, bp, &mut out).unwrap();
    let expected_moved = bp.strength * (l0 - bp.threshold_fraction * fs);
    let sum_in: f64 = scene.data().iter().map(|&v| f64::from(v)).sum();
    let sum_out: f64 = out.data().iter().map(|&v| f64::from(v)).sum();
    // The source's own share of the spread: the centre tap of each PSF, squared.
    let centre = |sigma: f64| {
        let k = GaussianKernel::with_radius(sigma, (3.0 * sigma).ceil() as usize).unwrap();
        f64::from(k.weights()[k.radius()]).powi(2)
    };
    let w_c = (1.0 - bp.halo_weight) * centre(bp.core_sigma_px)
        + bp.halo_weight * centre(bp.halo_sigma_px);
    let added: f64 = sum_out - f64::from(out.get(cx, cy));
    let expected_added = expected_moved * (1.0 - w_c);
    println!(
        "moved {moved:.6} (expected {expected_moved:.6}); Σ out/Σ in − 1 = {:.2e}; added around {added:.6} (expected {expected_added:.6}, rel {:.2e})",
        sum_out / sum_in - 1.0,
        rel(added, expected_added)
    );
    assert!(rel(moved, expected_moved) < BLOOM_FLOAT_REL_TOL);
    assert!(rel(sum_out, sum_in) < BLOOM_FLOAT_REL_TOL);
    assert!(rel(added, expected_added) < BLOOM_FLOAT_REL_TOL);
    let halo_r = (3.0 * bp.halo_sigma_px).ceil() as usize;
    assert!(out.get(cx + 5, cy) > 0.0 && out.get(cx, cy + halo_r) > 0.0);
    assert_eq!(out.get(cx + halo_r + 1, cy), 0.0);
    assert!(
        f64::from(out.get(cx, cy)) >= fs,
        "the source still saturates"
    );

    // Through the sensor: the raw codes around the (clipped) source add up to the same light.
    let s = VisSensor::new(p.clone(), 1).unwrap();
    let f = s.expose(&scene, 0).unwrap();
    let gain = (65535.0 - f64::from(p.black_level_raw)) / fs;
    let raw_added: f64 = f
        .raw
        .data()
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != cy * w + cx)
        .map(|(_, &r)| (f64::from(r) - f64::from(p.black_level_raw)) / gain)
        .sum();
    println!(
        "sensor: {} saturated, light around the source from raw {raw_added:.6} (rel {:.2e}), 8-bit at +1/+5/+12/+24 px: {} {} {} {}",
        f.saturated_pixels,
        rel(raw_added, expected_added),
        f.image.get(cx + 1, cy),
        f.image.get(cx + 5, cy),
        f.image.get(cx + 12, cy),
        f.image.get(cx + 24, cy)
    );
    assert!(rel(raw_added, expected_added) < BLOOM_RAW_REL_TOL);
    assert_eq!(f.raw.get(cx, cy), 65535);
}

/// Below the threshold nothing blooms: the output is bit-identical with bloom off.
#[test]
fn vis_nothing_blooms_below_saturation() {
    let fs = VisSensorParams::default().full_scale_radiance_w_m2_sr as f32;
    let scene = GrayF32::from_fn(128, 96, |x, y| {
        if (x + y) % 9 == 0 {
            0.999 * fs
        } else {
            0.3 * fs
        }
    });
    let on = VisSensorParams {
        bloom: BloomParams {
            strength: 1.0,
            ..BloomParams::default()
        },
        ..VisSensorParams::default()
    };
    let off = VisSensorParams {
        bloom: BloomParams {
            strength: 0.0,
            ..BloomParams::default()
        },
        ..VisSensorParams::default()
    };
    let a = VisSensor::new(on.clone(), 5)
        .unwrap()
        .expose(&scene, 2)
        .unwrap();
    let b = VisSensor::new(off, 5).unwrap().expose(&scene, 2).unwrap();
    assert_eq!(a, b);
    let mut out = GrayF32::new(0, 0);
    assert_eq!(
        bloom(&scene, f64::from(fs), &on.bloom, &mut out).unwrap(),
        0.0
    );
    assert_eq!(out, scene);
}

// ---------------------------------------------------------------------------------------------
// TIR

const TIR_W: usize = 640;
const TIR_H: usize = 512;

fn tir(params: TirSensorParams, seed: u64) -> TirSensor {
    TirSensor::new(params, TIR_W, TIR_H, seed).unwrap()
}

fn no_noise() -> TirSensorParams {
    TirSensorParams {
        netd_k: 0.0,
        fpn: FpnParams {
            column_offset_sigma_k: 0.0,
            column_gain_sigma: 0.0,
            row_offset_sigma_k: 0.0,
            pixel_gain_sigma: 0.0,
            pixel_offset_sigma_k: 0.0,
        },
        optics_blur_sigma_px: 0.0,
        ..TirSensorParams::default()
    }
}

/// The fixed pattern is the same every frame for one camera seed and another for another seed;
/// the temporal noise is new each frame but the same for the same frame on any number of threads.
#[test]
fn tir_fpn_is_fixed_per_camera_seed() {
    let p = TirSensorParams {
        netd_k: 0.0,
        ..TirSensorParams::default()
    };
    let scene = GrayF32::filled(TIR_W, TIR_H, 40.0);
    let s1 = tir(p.clone(), 1);
    let a = s1.expose(&scene, 0).unwrap();
    assert_eq!(a, s1.expose(&scene, 917).unwrap());
    assert_eq!(a, tir(p.clone(), 1).expose(&scene, 3).unwrap());
    let b = tir(p, 2).expose(&scene, 0).unwrap();
    let differing = a
        .raw
        .data()
        .iter()
        .zip(b.raw.data())
        .filter(|(x, y)| x != y)
        .count();
    println!(
        "seed 1 vs 2: {differing} of {} raw codes differ",
        TIR_W * TIR_H
    );
    assert!(differing > TIR_W * TIR_H * 9 / 10);
    // With temporal noise on, frames differ but stay deterministic.
    let s = tir(TirSensorParams::default(), 1);
    assert_ne!(
        s.expose(&scene, 0).unwrap().raw,
        s.expose(&scene, 1).unwrap().raw
    );
    assert_eq!(s.expose(&scene, 1).unwrap(), s.expose(&scene, 1).unwrap());
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    assert_eq!(
        s.expose(&scene, 1).unwrap(),
        one.install(|| s.expose(&scene, 1).unwrap())
    );
}

/// On a dark (zero-radiance) frame the column means vary with the column offsets' σ and the
/// row means with the row offsets' σ (each plus the pixel and temporal noise averaged down).
#[test]
fn tir_column_and_row_structure() {
    const STREAK_SIGMA_REL_TOL: f64 = 0.1; // measured 0.019 / 0.054; σ of the estimates 0.028 / 0.031
    let p = TirSensorParams::default();
    let s = tir(p.clone(), 3);
    let f = s.expose(&GrayF32::new(TIR_W, TIR_H), 0).unwrap();
    let k = s.dn_per_kelvin();
    let val = |x: usize, y: usize| f64::from(f.raw.get(x, y)) / k;
    let col_means: Vec<f64> = (0..TIR_W)
        .map(|x| (0..TIR_H).map(|y| val(x, y)).sum::<f64>() / TIR_H as f64)
        .collect();
    let row_means: Vec<f64> = (0..TIR_H)
        .map(|y| (0..TIR_W).map(|x| val(x, y)).sum::<f64>() / TIR_W as f64)
        .collect();
    let fp = &p.fpn;
    let white = fp.pixel_offset_sigma_k.powi(2) + p.netd_k.powi(2);
    let col_expected = (fp.column_offset_sigma_k.powi(2) + white / TIR_H as f64).sqrt();
    let row_expected = (fp.row_offset_sigma_k.powi(2) + white / TIR_W as f64).sqrt();
    let (_, col_std) = mean_std(col_means);
    let (_, row_std) = mean_std(row_means);
    println!(
        "column means σ {col_std:.4} K (expected {col_expected:.4}, rel {:.3}); row means σ {row_std:.4} K (expected {row_expected:.4}, rel {:.3})",
        rel(col_std, col_expected),
        rel(row_std, row_expected)
    );
    assert!(rel(col_std, col_expected) < STREAK_SIGMA_REL_TOL);
    assert!(rel(row_std, row_expected) < STREAK_SIGMA_REL_TOL);
}

/// Temporal noise on a 300 K blackbody scene, from the difference of two frames (which cancels
/// the FPN): NETD in K-equivalent.
#[test]
fn tir_temporal_noise_is_the_netd() {
    const NETD_REL_TOL: f64 = 0.01; // measured 5.6e-3, of which 4.6e-3 is the ADC's rounding
    let p = TirSensorParams::default();
    let s = tir(p.clone(), 4);
    let l300 = s.band_table().radiance(300.0) as f32;
    let scene = GrayF32::filled(TIR_W, TIR_H, l300);
    let (a, b) = (s.expose(&scene, 10).unwrap(), s.expose(&scene, 11).unwrap());
    let (_, sd) = mean_std(
        a.raw
            .data()
            .iter()
            .zip(b.raw.data())
            .map(|(&x, &y)| f64::from(x) - f64::from(y)),
    );
    let netd = sd / std::f64::consts::SQRT_2 / s.dn_per_kelvin();
    println!(
        "{:.2} DN/K at 300 K, temporal σ {:.3} DN; measured NETD {netd:.5} K (parameter {}, rel {:.2e})",
        s.dn_per_kelvin(),
        s.temporal_noise_dn(),
        p.netd_k,
        rel(netd, p.netd_k)
    );
    assert!(rel(netd, p.netd_k) < NETD_REL_TOL);
}

/// Codes stay in 0..=16383: a 600 K scene saturates every pixel, a dark one sits near D₀.
#[test]
fn tir_codes_stay_in_14_bits() {
    let s = tir(TirSensorParams::default(), 5);
    let hot = s
        .expose(
            &GrayF32::filled(TIR_W, TIR_H, s.band_table().radiance(600.0) as f32),
            0,
        )
        .unwrap();
    assert!(hot.raw.data().iter().all(|&v| v == 16383));
    assert_eq!(hot.saturated_pixels, TIR_W * TIR_H);
    assert!(hot.image.data().iter().all(|&v| v == 255));
    let dark = s.expose(&GrayF32::new(TIR_W, TIR_H), 0).unwrap();
    let (lo, hi) = dark
        .raw
        .data()
        .iter()
        .fold((u16::MAX, 0), |(a, b), &v| (a.min(v), b.max(v)));
    println!("dark frame codes {lo}–{hi}");
    assert!(lo > 0 && hi < 2048 && dark.saturated_pixels == 0);
    let gradient = GrayF32::from_fn(TIR_W, TIR_H, |x, _| x as f32);
    let f = s.expose(&gradient, 1).unwrap();
    assert!(f.raw.data().iter().all(|&v| v <= 16383));
}

/// Noise off: blackbody scenes land on the 8-bit value of their temperature (±1 DN for the 14-bit
/// rounding), for both mappings.
#[test]
fn tir_map8_of_known_temperatures() {
    let s = tir(no_noise(), 6);
    let Map8::LinearTemperature { t_low_k, t_high_k } = s.params().map8 else {
        panic!("default mapping changed")
    };
    let mut worst = 0i32;
    for t in [
        150.0, 170.0, 200.0, 250.0, 273.15, 300.0, 350.0, 400.0, 420.0, 450.0,
    ] {
        let f = s
            .expose(
                &GrayF32::filled(TIR_W, TIR_H, s.band_table().radiance(t) as f32),
                0,
            )
            .unwrap();
        let expected = (255.0 * (t - t_low_k) / (t_high_k - t_low_k))
            .clamp(0.0, 255.0)
            .round() as i32;
        let got = i32::from(f.image.get(0, 0));
        println!(
            "T = {t:6.2} K: raw {}, 8-bit {got} (expected {expected})",
            f.raw.get(0, 0)
        );
        worst = worst.max((got - expected).abs());
        assert!(f.image.data().iter().all(|&v| i32::from(v) == got));
    }
    assert!(worst <= 1, "worst {worst} DN");
    // The radiometric alternative, from zero radiance to 420 K.
    let lin = TirSensorParams {
        map8: Map8::LinearRadiance {
            t_low_k: 0.0,
            t_high_k: 420.0,
        },
        ..no_noise()
    };
    let s = tir(lin, 6);
    let l420 = s.band_table().radiance(420.0);
    for t in [200.0, 300.0, 400.0] {
        let l = s.band_table().radiance(t);
        let f = s
            .expose(&GrayF32::filled(TIR_W, TIR_H, l as f32), 0)
            .unwrap();
        let expected = (255.0 * l / l420).round() as i32;
        println!(
            "linear radiance: T = {t} K → {} (expected {expected})",
            f.image.get(0, 0)
        );
        assert!((i32::from(f.image.get(0, 0)) - expected).abs() <= 1);
    }
}

/// Deep space (3 K, zero radiance to f64) with the default noise and FPN maps to 0 DN almost
/// everywhere, far below the mask's threshold.
#[test]
fn tir_cold_sky_maps_to_zero() {
    const SKY_NONZERO_FRACTION_TOL: f64 = 1e-5; // measured 0 (the window starts ≈ 4.5σ up)
    const SKY_MAX_DN8: u8 = 2; // measured 0
    let s = tir(TirSensorParams::default(), 7);
    let l3 = s.band_table().radiance(3.0) as f32;
    println!("L(3 K) = {l3:e} W/(m²·sr)");
    let mut nonzero = 0usize;
    let mut max = 0u8;
    for frame in 0..4 {
        let f = s.expose(&GrayF32::filled(TIR_W, TIR_H, l3), frame).unwrap();
        nonzero += f.image.data().iter().filter(|&&v| v > 0).count();
        max = max.max(*f.image.data().iter().max().unwrap());
    }
    let frac = nonzero as f64 / (4 * TIR_W * TIR_H) as f64;
    println!("sky: {nonzero} non-zero 8-bit pixels in 4 frames ({frac:.2e}), max {max} DN");
    assert!(frac <= SKY_NONZERO_FRACTION_TOL && max <= SKY_MAX_DN8);
}

/// The optics blur keeps the light: away from the edges the raw codes sum to R·ΣL (noise off).
#[test]
fn tir_blur_keeps_the_image_sum() {
    const TIR_SUM_REL_TOL: f64 = 2e-5; // measured 4.9e-6 (14-bit rounding)
    let p = TirSensorParams {
        optics_blur_sigma_px: 1.2,
        ..no_noise()
    };
    let s = tir(p.clone(), 8);
    let scene = GrayF32::from_fn(TIR_W, TIR_H, |x, y| {
        if (200..420).contains(&x) && (150..330).contains(&y) {
            20.0 + ((x * 31 + y * 17) % 23) as f32 * 3.0
        } else {
            0.0
        }
    });
    let f = s.expose(&scene, 0).unwrap();
    let sum_l: f64 = scene.data().iter().map(|&v| f64::from(v)).sum();
    let sum_raw: f64 = f
        .raw
        .data()
        .iter()
        .map(|&v| f64::from(v) - p.zero_radiance_dn)
        .sum();
    let e = rel(sum_raw / s.responsivity(), sum_l);
    println!(
        "Σ(dn − D₀)/R = {:.6e}, ΣL = {sum_l:.6e}, rel {e:.2e}",
        sum_raw / s.responsivity()
    );
    assert!(e < TIR_SUM_REL_TOL);
    // The blur did act: an edge pixel is softened.
    let sharp = tir(no_noise(), 8).expose(&scene, 0).unwrap();
    assert_ne!(f.raw.get(200, 200), sharp.raw.get(200, 200));
}

// ---------------------------------------------------------------------------------------------
// Errors and parameters

#[test]
fn bad_inputs_and_params_name_the_culprit() {
    let vis = VisSensor::new(VisSensorParams::default(), 1).unwrap();
    let mut img = GrayF32::filled(10, 6, 1.0);
    img.set(3, 2, f32::NAN);
    let e = vis.expose(&img, 0).unwrap_err();
    println!("{e}");
    assert!(matches!(e, SensorError::Radiance { x: 3, y: 2, .. }));
    assert!(e.to_string().contains("(x = 3, y = 2)"));
    img.set(3, 2, 1.0);
    img.set(9, 5, -0.5);
    assert!(
        vis.expose(&img, 0)
            .unwrap_err()
            .to_string()
            .contains("(x = 9, y = 5)")
    );
    img.set(9, 5, f32::INFINITY);
    assert!(vis.expose(&img, 0).is_err());
    assert!(matches!(
        vis.expose(&GrayF32::new(0, 4), 0),
        Err(SensorError::Empty { .. })
    ));

    let vis_cases: Vec<(VisSensorParams, &str)> = vec![
        (
            VisSensorParams {
                full_scale_radiance_w_m2_sr: 0.0,
                ..Default::default()
            },
            "full_scale_radiance_w_m2_sr",
        ),
        (
            VisSensorParams {
                full_scale_radiance_w_m2_sr: f64::NAN,
                ..Default::default()
            },
            "full_scale_radiance_w_m2_sr",
        ),
        (
            VisSensorParams {
                raw_bits: 17,
                ..Default::default()
            },
            "raw_bits",
        ),
        (
            VisSensorParams {
                raw_bits: 10,
                ..Default::default()
            },
            "black_level_raw",
        ),
        (
            VisSensorParams {
                read_noise_dn8: -1.0,
                ..Default::default()
            },
            "read_noise_dn8",
        ),
        (
            VisSensorParams {
                bloom: BloomParams {
                    strength: 1.5,
                    ..Default::default()
                },
                ..Default::default()
            },
            "bloom.strength",
        ),
        (
            VisSensorParams {
                bloom: BloomParams {
                    halo_sigma_px: -2.0,
                    ..Default::default()
                },
                ..Default::default()
            },
            "bloom.halo_sigma_px",
        ),
        (
            VisSensorParams {
                bloom: BloomParams {
                    threshold_fraction: 0.0,
                    ..Default::default()
                },
                ..Default::default()
            },
            "bloom.threshold_fraction",
        ),
    ];
    for (p, field) in vis_cases {
        let e = VisSensor::new(p, 1).unwrap_err();
        println!("{e}");
        assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
    }

    let fpn = FpnParams::default;
    let tir_cases: Vec<(TirSensorParams, &str)> = vec![
        (
            TirSensorParams {
                netd_k: -0.05,
                ..Default::default()
            },
            "netd_k",
        ),
        (
            TirSensorParams {
                band_hi_m: 7e-6,
                ..Default::default()
            },
            "band_hi_m",
        ),
        (
            TirSensorParams {
                adc_bits: 4,
                ..Default::default()
            },
            "adc_bits",
        ),
        (
            TirSensorParams {
                zero_radiance_dn: 16383.0,
                ..Default::default()
            },
            "zero_radiance_dn",
        ),
        (
            TirSensorParams {
                full_scale_temperature_k: 1000.0,
                ..Default::default()
            },
            "full_scale_temperature_k",
        ),
        (
            TirSensorParams {
                fpn: FpnParams {
                    column_offset_sigma_k: -1.0,
                    ..fpn()
                },
                ..Default::default()
            },
            "fpn.column_offset_sigma_k",
        ),
        (
            TirSensorParams {
                fpn: FpnParams {
                    pixel_gain_sigma: f64::INFINITY,
                    ..fpn()
                },
                ..Default::default()
            },
            "fpn.pixel_gain_sigma",
        ),
        (
            TirSensorParams {
                optics_blur_sigma_px: -0.1,
                ..Default::default()
            },
            "optics_blur_sigma_px",
        ),
        (
            TirSensorParams {
                map8: Map8::LinearTemperature {
                    t_low_k: 300.0,
                    t_high_k: 200.0,
                },
                ..Default::default()
            },
            "map8.t_high_k",
        ),
    ];
    for (p, field) in tir_cases {
        let e = TirSensor::new(p, 64, 48, 1).unwrap_err();
        println!("{e}");
        assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
    }
    let bad_bloom = BloomParams {
        core_sigma_px: f64::NAN,
        ..BloomParams::default()
    };
    let e = bloom(&img, 400.0, &bad_bloom, &mut GrayF32::new(0, 0)).unwrap_err();
    assert!(e.to_string().contains("`bloom.core_sigma_px`"), "{e}");
    let e = bloom(&img, 0.0, &BloomParams::default(), &mut GrayF32::new(0, 0)).unwrap_err();
    assert!(
        e.to_string().contains("`full_scale_radiance_w_m2_sr`"),
        "{e}"
    );

    let t = TirSensor::new(TirSensorParams::default(), 64, 48, 1).unwrap();
    let e = t.expose(&GrayF32::new(48, 64), 0).unwrap_err();
    println!("{e}");
    assert!(matches!(
        e,
        SensorError::Size {
            width: 48,
            height: 64,
            ..
        }
    ));
    let mut bad = GrayF32::new(64, 48);
    bad.set(63, 47, -1.0);
    assert!(
        t.expose(&bad, 0)
            .unwrap_err()
            .to_string()
            .contains("(x = 63, y = 47)")
    );
    assert!(TirSensor::new(TirSensorParams::default(), 0, 48, 1).is_err());
}

/// A file whose every value differs from the defaults is read field by field; unknown fields
/// are errors at every level; the defaults survive a round trip.
#[test]
fn params_parse_every_field_and_reject_unknown_ones() {
    let vis: VisSensorParams = toml::from_str(
        r#"
        full_scale_radiance_w_m2_sr = 350.0
        raw_bits = 12
        black_level_raw = 64
        read_noise_dn8 = 0.5
        [bloom]
        threshold_fraction = 0.95
        strength = 0.5
        core_sigma_px = 1.0
        halo_sigma_px = 20.0
        halo_weight = 0.1
        "#,
    )
    .unwrap();
    let d = VisSensorParams::default();
    assert_ne!(
        vis.full_scale_radiance_w_m2_sr,
        d.full_scale_radiance_w_m2_sr
    );
    assert_ne!(vis.raw_bits, d.raw_bits);
    assert_ne!(vis.black_level_raw, d.black_level_raw);
    assert_ne!(vis.read_noise_dn8, d.read_noise_dn8);
    let (b, db) = (&vis.bloom, &d.bloom);
    assert!(b.threshold_fraction != db.threshold_fraction && b.strength != db.strength);
    assert!(b.core_sigma_px != db.core_sigma_px && b.halo_sigma_px != db.halo_sigma_px);
    assert_ne!(b.halo_weight, db.halo_weight);
    assert!(VisSensor::new(vis, 1).is_ok());

    let tir: TirSensorParams = toml::from_str(
        r#"
        band_lo_m = 8.0e-6
        band_hi_m = 14.0e-6
        netd_k = 0.04
        reference_temperature_k = 290.0
        adc_bits = 16
        zero_radiance_dn = 2000.0
        full_scale_temperature_k = 450.0
        optics_blur_sigma_px = 0.8
        [fpn]
        column_offset_sigma_k = 0.3
        column_gain_sigma = 0.004
        row_offset_sigma_k = 0.05
        pixel_gain_sigma = 0.003
        pixel_offset_sigma_k = 0.07
        [map8]
        kind = "linear_radiance"
        t_low_k = 100.0
        t_high_k = 400.0
        "#,
    )
    .unwrap();
    let d = TirSensorParams::default();
    assert!(tir.band_lo_m != d.band_lo_m && tir.band_hi_m != d.band_hi_m && tir.netd_k != d.netd_k);
    assert!(tir.reference_temperature_k != d.reference_temperature_k && tir.adc_bits != d.adc_bits);
    assert!(tir.zero_radiance_dn != d.zero_radiance_dn);
    assert!(tir.full_scale_temperature_k != d.full_scale_temperature_k);
    assert_ne!(tir.optics_blur_sigma_px, d.optics_blur_sigma_px);
    let (f, df) = (&tir.fpn, &d.fpn);
    assert!(
        f.column_offset_sigma_k != df.column_offset_sigma_k
            && f.column_gain_sigma != df.column_gain_sigma
    );
    assert!(
        f.row_offset_sigma_k != df.row_offset_sigma_k && f.pixel_gain_sigma != df.pixel_gain_sigma
    );
    assert_ne!(f.pixel_offset_sigma_k, df.pixel_offset_sigma_k);
    assert_eq!(
        tir.map8,
        Map8::LinearRadiance {
            t_low_k: 100.0,
            t_high_k: 400.0
        }
    );
    assert!(TirSensor::new(tir, 32, 16, 1).is_ok());

    for bad in [
        "full_scale_radiance_w_m2_sr = 1.0\nraw_bits = 16\nblack_level_raw = 0\nread_noise_dn8 = 1.0\nexposure_s = 1.0\n[bloom]\nthreshold_fraction = 1.0\nstrength = 0.1\ncore_sigma_px = 1.0\nhalo_sigma_px = 1.0\nhalo_weight = 0.1\n",
        "full_scale_radiance_w_m2_sr = 1.0\nraw_bits = 16\nblack_level_raw = 0\nread_noise_dn8 = 1.0\n[bloom]\nthreshold_fraction = 1.0\nstrength = 0.1\ncore_sigma_px = 1.0\nhalo_sigma_px = 1.0\nhalo_weight = 0.1\nsize = 3\n",
    ] {
        let e = toml::from_str::<VisSensorParams>(bad).unwrap_err();
        println!("{}", e.message());
        assert!(e.message().contains("unknown field"));
    }
    let map_bad = toml::from_str::<Map8>(
        "kind = \"linear_temperature\"\nt_low_k = 1.0\nt_high_k = 2.0\ngamma = 2.2\n",
    );
    assert!(map_bad.is_err(), "{map_bad:?}");
    assert!(toml::from_str::<Map8>("kind = \"agc\"\n").is_err());

    let vis_round: VisSensorParams =
        toml::from_str(&toml::to_string(&VisSensorParams::default()).unwrap()).unwrap();
    assert_eq!(vis_round, VisSensorParams::default());
    let tir_round: TirSensorParams =
        toml::from_str(&toml::to_string(&TirSensorParams::default()).unwrap()).unwrap();
    assert_eq!(tir_round, TirSensorParams::default());
}
