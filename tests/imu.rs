//! The relative IMU: its truth is the derivative of the truth trajectory, dead reckoning with a
//! perfect IMU reproduces the trajectory, and its errors have the statistics of the model.

use vistir::frames::Vector3;
use vistir::imu::{Accel, Gyro, ImuNoiseParams, ImuSample, ImuSimulator, NavState, dead_reckon};
use vistir::scenario::{AttitudeMode, Scenario, TruthSeries, generate_truth};

fn one_orbit(name: &str) -> TruthSeries {
    let (base, lvlh) = match name.strip_suffix("+lvlh") {
        Some(base) => (base, true),
        None => (name, false),
    };
    let mut s = Scenario::builtin(base).unwrap();
    if lvlh {
        s.target_attitude.mode = AttitudeMode::Lvlh;
    }
    s.duration_s = 5560.0; // one 5,553.5 s orbit, rounded up to the image grid
    generate_truth(&s, |_| {}).unwrap()
}

/// Every attitude mode: inertial, spinning, Hill-fixed (the last also at the flyby's ranges).
const CASES: [&str; 5] = [
    "15m-range",
    "15m-range-rotating-target",
    "flyby",
    "15m-range+lvlh",
    "flyby+lvlh",
];

/// The IMU's accel and gyro against central differences of the truth's own poses. The
/// accelerometer check differences positions 2 s apart: the positions are differences of two
/// 7e6 m ECI vectors (round-off ~1e-9 m), which a 0.1 s second difference would amplify to
/// 1e-7 m/s². Measured: accel ≤ 1.6e-9 m/s² (of ~2e-5), gyro ≤ 4.4e-7 of |ω| (the O(h²)
/// error of the 0.1 s difference).
#[test]
fn imu_truth_is_the_derivative_of_the_pose() {
    const ACCEL_FD_TOL: f64 = 4e-9; // m/s²: round-off of positions (~1e-9 m) over (2 s)²
    const GYRO_FD_REL_TOL: f64 = 2e-6; // of |ω|: the O(h²) term of a 0.1 s central difference
    const H: usize = 20; // samples (2 s)
    let (mut worst_a, mut worst_g) = (0.0, 0.0);
    for name in CASES {
        let truth = one_orbit(name);
        let s = &truth.samples;
        let dt = s[1].t - s[0].t;
        for k in (H..s.len() - H).step_by(1111) {
            let p = |i: usize| s[i].target_from_cam.translation().raw();
            let h = H as f64 * dt;
            let acc_target = (p(k + H) - p(k) * 2.0 + p(k - H)) / (h * h);
            let acc_cam = s[k].target_from_cam.rotation().matrix().transpose() * acc_target;
            let e = (acc_cam - s[k].imu.accel.0.raw()).norm();
            worst_a = f64::max(worst_a, e);
            assert!(e < ACCEL_FD_TOL, "{name} sample {k}: accel error {e:e}");
            let r = |i: usize| s[i].target_from_cam.rotation();
            let w_fd = (r(k).inverse() * r(k + 1)).log() / dt;
            let w_fd_back = (r(k - 1).inverse() * r(k)).log() / dt;
            let w = s[k].imu.gyro.0.raw();
            let e = ((w_fd + w_fd_back) * 0.5 - w).norm() / w.norm();
            worst_g = f64::max(worst_g, e);
            assert!(
                e < GYRO_FD_REL_TOL,
                "{name} sample {k}: gyro relative error {e:e}"
            );
        }
    }
    eprintln!(
        "IMU truth vs finite differences: accel {worst_a:.2e} m/s², gyro {worst_g:.2e} of |ω|"
    );
}

/// Measured: ≤ 5.9e-7 m after one orbit over all five cases; the bound is 1e-3 m, and the
/// bound here is 1e-5 m.
#[test]
fn noise_free_dead_reckoning_reproduces_the_truth() {
    const DEAD_RECKONING_TOL_M: f64 = 1e-5;
    for name in CASES {
        let truth = one_orbit(name);
        let imu = truth.imu();
        let s0 = &truth.samples[0];
        let states = dead_reckon(
            NavState {
                target_from_cam: s0.target_from_cam,
                velocity: s0.velocity,
            },
            &imu,
        );
        let worst = states
            .iter()
            .zip(&truth.samples)
            .map(|(e, t)| {
                (e.target_from_cam.translation() - t.target_from_cam.translation()).norm()
            })
            .fold(0.0, f64::max);
        eprintln!(
            "{name}: noise-free dead reckoning, worst position error over one orbit {worst:.3e} m"
        );
        assert!(worst < DEAD_RECKONING_TOL_M, "{name}: {worst} m");
    }
}

fn still(n: usize, rate: f64) -> Vec<ImuSample> {
    (0..n)
        .map(|k| ImuSample {
            t: k as f64 / rate,
            accel: Accel(Vector3::zeros()),
            gyro: Gyro(Vector3::zeros()),
        })
        .collect()
}

/// The paper's accelerometer error, doubly integrated for 24 h: the model doc predicts
/// √(S/3)·t^{3/2} with S = Δt·B²/(1−c)², i.e. 92.7 m per axis. Measured over 16 seeds × 3 axes:
/// see the printed RMS (within 20 % of the prediction).
#[test]
fn accel_error_grows_to_the_papers_order_over_a_day() {
    const GROWTH_REL_TOL: f64 = 0.2; // 48 samples: RMS standard error ≈ 10 %
    let rate = 10.0;
    let n = (24.0 * 3600.0 * rate) as usize;
    let params = ImuNoiseParams {
        gyro_noise_density_rad_s_per_sqrt_hz: 0.0,
        gyro_bias_instability_rad_s: 0.0,
        gyro_random_walk_rad_s_sqrt_hz: 0.0,
        ..ImuNoiseParams::default()
    };
    let zero = still(n, rate);
    let mut sum_sq = 0.0;
    let mut count = 0;
    for seed in 0..16 {
        let measured = ImuSimulator::new(params.clone(), rate, seed).measure_all(&zero);
        let start = NavState {
            target_from_cam: vistir::frames::Pose::identity(),
            velocity: Vector3::zeros(),
        };
        // Only the end point matters; integrate directly rather than keep 864k poses.
        let end = *dead_reckon(start, &measured).last().unwrap();
        let p = end.target_from_cam.translation().raw();
        sum_sq += p.norm_squared();
        count += 3;
    }
    let rms = (sum_sq / count as f64).sqrt();
    let b: f64 = params.accel_bias_instability_m_s2;
    let c = params.bias_instability_pole;
    let spectral = b * b / (1.0 - c).powi(2) / rate;
    let predicted = (spectral / 3.0).sqrt() * (24.0f64 * 3600.0).powf(1.5);
    eprintln!(
        "accel-only error after 24 h: RMS {rms:.1} m per axis (model {predicted:.1} m; 3-D ≈ {:.0} m)",
        rms * 3f64.sqrt()
    );
    assert!(
        (rms / predicted - 1.0).abs() < GROWTH_REL_TOL,
        "{rms} vs {predicted}"
    );
    assert!(
        rms > 50.0 && rms < 500.0,
        "paper: hundreds of metres over 24 h"
    );
}

/// White noise, AR(1) bias and random walk each have their model's variance (gyro axes, one
/// term at a time, many samples). Tolerance: 5 % on a variance from ≥ 1e5 samples (≤ 1 % 1σ for
/// white noise; the random walk uses 400 independent walks, ≈ 7 % 1σ, so 20 %).
#[test]
fn error_terms_have_their_model_statistics() {
    let rate = 10.0;
    let zero_all = ImuNoiseParams::noise_free();
    let gyro_errors = |p: ImuNoiseParams, n: usize, seed: u64| -> Vec<nalgebra::Vector3<f64>> {
        ImuSimulator::new(p, rate, seed)
            .measure_all(&still(n, rate))
            .iter()
            .map(|m| m.gyro.0.raw())
            .collect()
    };
    let var = |xs: &[f64]| xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64;

    let white = gyro_errors(
        ImuNoiseParams {
            gyro_noise_density_rad_s_per_sqrt_hz: 1e-6,
            ..zero_all.clone()
        },
        100_000,
        7,
    );
    let v = var(&white.iter().map(|e| e.x).collect::<Vec<_>>());
    let expected = 1e-12 * rate;
    assert!(
        (v / expected - 1.0).abs() < 0.05,
        "white: {v:e} vs {expected:e}"
    );

    let bi = gyro_errors(
        ImuNoiseParams {
            gyro_bias_instability_rad_s: 1e-6,
            ..zero_all.clone()
        },
        100_000,
        8,
    );
    let v = var(&bi.iter().map(|e| e.y).collect::<Vec<_>>());
    let expected = 1e-12 / (1.0 - 0.25);
    assert!(
        (v / expected - 1.0).abs() < 0.05,
        "bias instability: {v:e} vs {expected:e}"
    );
    let lag1 = bi.windows(2).map(|w| w[0].y * w[1].y).sum::<f64>() / (bi.len() - 1) as f64 / v;
    assert!((lag1 - 0.5).abs() < 0.02, "AR(1) lag-1 correlation {lag1}");

    let walk_end: Vec<f64> = (0..400)
        .map(|seed| {
            gyro_errors(
                ImuNoiseParams {
                    gyro_random_walk_rad_s_sqrt_hz: 1e-6,
                    ..zero_all.clone()
                },
                1000,
                1000 + seed,
            )
            .last()
            .unwrap()
            .z
        })
        .collect();
    let v = var(&walk_end);
    let expected = 1e-12 * (1000.0 / rate); // K²·t
    assert!(
        (v / expected - 1.0).abs() < 0.2,
        "random walk: {v:e} vs {expected:e}"
    );
}

#[test]
fn imu_noise_is_seeded() {
    let truth = still(500, 10.0);
    let p = ImuNoiseParams::default();
    let a = ImuSimulator::new(p.clone(), 10.0, 5).measure_all(&truth);
    let b = ImuSimulator::new(p.clone(), 10.0, 5).measure_all(&truth);
    let c = ImuSimulator::new(p, 10.0, 6).measure_all(&truth);
    assert_eq!(a, b);
    assert_ne!(a, c);
    // Zeroing one term leaves the others' draws unchanged.
    let no_accel = ImuNoiseParams {
        accel_bias_instability_m_s2: 0.0,
        ..ImuNoiseParams::default()
    };
    let d = ImuSimulator::new(no_accel, 10.0, 5).measure_all(&truth);
    assert!(a.iter().zip(&d).all(|(x, y)| x.gyro == y.gyro));
}
