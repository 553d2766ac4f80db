//! The VIO backend on the synthetic scene (landmarks on the bus-sized box, the `15m-range` truth,
//! the VIS intrinsics): accuracy noise-free, bounded drift with the paper's noise, a blank
//! stretch, determinism.
//!
//! The default runs cover the first [`SHORT_FRAMES`] frames (opt-level 1 keeps them to seconds);
//! the full first orbit is left out of the default run (ignored, with a reason) — run it with
//! `cargo test --release --test vio_synthetic -- --ignored --nocapture`.

use std::sync::OnceLock;

use vistir::imu::ImuNoiseParams;
use vistir::scenario::{Scenario, TruthSeries, generate_truth};
use vistir::slam::FrameEstimate;
use vistir::slam::preintegration::PreintegrationParams;
use vistir::slam::synthetic::{ImuMode, SyntheticParams, SyntheticScene, run_vio};
use vistir::slam::vio::VioParams;

/// Frames of the default (short) runs: 400 s of the orbit.
const SHORT_FRAMES: usize = 40;
/// One orbit of the 15 m scenario at 0.1 Hz (period ≈ 5,554 s).
const ORBIT_FRAMES: usize = 556;

/// The requirement for noise-free pixels and IMU, over one orbit. Measured on the
/// default 40 frames: 1.7e-5 m / 4.0e-5° at most (with a blank stretch 15..25: 1.7e-5 m).
const NOISE_FREE_MAX_POSITION_ERROR_M: f64 = 0.01;

fn scenario() -> Scenario {
    Scenario::builtin("15m-range").expect("built-in scenario")
}

/// The `15m-range` truth (its first orbit and a little more: the truth of a shortened run is
/// the same trajectory, the fitted initial velocity depends only on the first ten orbits).
fn truth() -> &'static TruthSeries {
    static TRUTH: OnceLock<TruthSeries> = OnceLock::new();
    TRUTH.get_or_init(|| {
        let mut s = scenario();
        s.duration_s = (ORBIT_FRAMES as f64 + 4.0) / s.timing.image_rate_hz;
        generate_truth(&s, |_| {}).expect("truth of 15m-range")
    })
}

fn scene(params: SyntheticParams) -> SyntheticScene {
    SyntheticScene::new(params, scenario().cameras.vis.intrinsics(), truth()).expect("scene")
}

/// Position error (m) and rotation error (rad) of every estimate against the truth.
fn errors(scene: &SyntheticScene, first: usize, est: &[FrameEstimate]) -> Vec<(f64, f64)> {
    est.iter()
        .enumerate()
        .map(|(i, e)| {
            let t = &scene.frames()[first + i];
            assert!((t.t - e.t).abs() < 1e-9);
            let dp = e
                .target_from_cam
                .translation()
                .distance(&t.target_from_cam.translation());
            let dr =
                (e.target_from_cam.rotation().inverse() * t.target_from_cam.rotation()).angle();
            (dp, dr)
        })
        .collect()
}

/// Longest run of frames after the tenth with fewer than 10 landmarks (see the noise-free test).
const RETRIANGULATION_GAP_FRAMES: usize = 3;

struct Summary {
    max_m: f64,
    mean_m: f64,
    max_deg: f64,
    mean_deg: f64,
}

fn summary(errs: &[(f64, f64)]) -> Summary {
    let n = errs.len() as f64;
    Summary {
        max_m: errs.iter().map(|e| e.0).fold(0.0, f64::max),
        mean_m: errs.iter().map(|e| e.0).sum::<f64>() / n,
        max_deg: errs.iter().map(|e| e.1).fold(0.0, f64::max).to_degrees(),
        mean_deg: errs.iter().map(|e| e.1).sum::<f64>() / n * 180.0 / std::f64::consts::PI,
    }
}

fn print(what: &str, s: &Summary, est: &[FrameEstimate]) {
    let ok = est.iter().filter(|e| e.tracking_ok).count();
    let lm = est.iter().map(|e| e.n_landmarks).sum::<usize>() as f64 / est.len() as f64;
    println!(
        "{what}: {} frames, position max {:.3e} m mean {:.3e} m, rotation max {:.3e}° mean {:.3e}°, tracking {ok}/{}, {lm:.1} landmarks/frame",
        est.len(),
        s.max_m,
        s.mean_m,
        s.max_deg,
        s.mean_deg,
        est.len()
    );
}

fn noise_free(frames: usize) -> (Summary, Vec<FrameEstimate>) {
    let scene = scene(SyntheticParams::default());
    let est = run_vio(&scene, VioParams::default(), 0..frames, |_| false).expect("VIO run");
    let s = summary(&errors(&scene, 0, &est));
    print("noise-free", &s, &est);
    (s, est)
}

#[test]
fn noise_free_short_stretch_is_within_a_centimetre() {
    let (s, est) = noise_free(SHORT_FRAMES);
    assert!(
        s.max_m <= NOISE_FREE_MAX_POSITION_ERROR_M,
        "{:.3e} m",
        s.max_m
    );
    assert!(est.iter().all(|e| e.tracking_ok));
    // Vision constrained every frame once landmarks exist, except while the landmarks that
    // left with the oldest keyframe (all of them: the scene's tracks are as old as the run)
    // are triangulated again, which waits for 1° of parallax: measured 3 frames (27–29).
    let counts: Vec<usize> = est.iter().map(|e| e.n_landmarks).collect();
    println!("landmarks per frame: {counts:?}");
    let longest_gap = counts[10..]
        .split(|&n| n >= 10)
        .map(<[usize]>::len)
        .max()
        .unwrap_or(0);
    assert!(
        longest_gap <= RETRIANGULATION_GAP_FRAMES,
        "{longest_gap} consecutive frames with fewer than 10 landmarks"
    );
}

/// Measured (release, 556 frames): 9.23e-3 m at most, mean 3.31e-3 m, rotation 0.043° max
/// (mean 0.016°), every frame tracked, 141.0 landmarks per frame (before the landmarks left
/// with their oldest keyframe: 8.80e-3 m, 1.86e-3 m, 0.022°).
#[test]
#[ignore = "one orbit (556 frames): run with --release -- --ignored"]
fn noise_free_orbit_is_within_a_centimetre() {
    let (s, _) = noise_free(ORBIT_FRAMES);
    assert!(
        s.max_m <= NOISE_FREE_MAX_POSITION_ERROR_M,
        "{:.3e} m",
        s.max_m
    );
}

fn noisy_params() -> (SyntheticParams, VioParams) {
    let s = scenario();
    let scene = SyntheticParams {
        pixel_noise_px: 0.5,
        imu: ImuMode::Simulated {
            noise: ImuNoiseParams::default(),
            seed: s.seeds.imu,
        },
        ..SyntheticParams::default()
    };
    let vio = VioParams {
        preintegration: PreintegrationParams::from_imu_noise(
            &s.imu,
            s.timing.imu_rate_hz,
            vistir::frames::Vector3::zeros(),
        )
        .unwrap(),
        ..VioParams::default()
    };
    (scene, vio)
}

fn noisy(frames: usize) -> Summary {
    let (sp, vp) = noisy_params();
    let scene = scene(sp);
    let est = run_vio(&scene, vp, 0..frames, |_| false).expect("VIO run");
    let s = summary(&errors(&scene, 0, &est));
    print("0.5 px + paper IMU", &s, &est);
    s
}

/// Drift with 0.5 px and the paper's IMU over the short run (deterministic, seeded): measured
/// 4.55 cm / 0.332° at most (mean 1.94 cm / 0.138°). The error is the weak-perspective mode of
/// a 25° camera 15 m out — turning the camera by δθ and moving it 15 m·δθ sideways changes the
/// image by ~0.1 px — driven by the gyro's rate random walk (1e-6 rad/s·√Hz), which the
/// pixels cannot correct at σ = 3 px: with the true IMU and the same pixel noise the error stays
/// below 1 cm (printed by the scratch runs noted in the closing report).
///
/// With the landmarks that an expiring keyframe saw marginalised with it (the VIO's default
/// since the per-frame latency work, Kimera's smart-factor behaviour; gtsam's rule kept them
/// and was 40× slower per frame), the same run measures 6.69 cm / 0.322° at most (mean
/// 2.29 cm / 0.139°): the bound moved from 5 cm to 7 cm for that reason.
const NOISY_SHORT_MAX_M: f64 = 0.07;
const NOISY_SHORT_MAX_DEG: f64 = 0.35;

#[test]
fn noisy_short_stretch_drift_is_bounded() {
    let s = noisy(SHORT_FRAMES);
    assert!(s.max_m < NOISY_SHORT_MAX_M, "{:.3e} m", s.max_m);
    assert!(s.max_deg < NOISY_SHORT_MAX_DEG, "{:.3e}°", s.max_deg);
}

/// Drift over the whole first orbit with 0.5 px and the paper's IMU (release, seeded): measured
/// 1.211 m at most, mean 0.632 m; rotation 5.49° at most, mean 3.09°. For scale, the paper's
/// Kimera on rendered 15m-range VIS reports a mean of 0.92 m / 3.08° (SPECS §11). The bounds sit
/// just above the measured run, so a regression in the backend shows.
///
/// Before the per-frame latency work the same run measured 0.997 m / 0.224 m / 2.78° (bounds
/// 1.1 m, 0.25 m, 3°): landmarks then stayed until their last observer left (gtsam's rule),
/// and this scene's tracks never end, so every landmark lived the whole orbit — a map, not
/// odometry — at 0.4–2 s per frame. Now each leaves with the oldest keyframe that saw it
/// (Kimera's smart-factor rule, ~40 ms per frame) and is triangulated again from the drifting
/// window, hence the larger drift; the frontend's tracks live at most 25 frames, so on images
/// the two rules keep nearly the same information. The bounds were moved for that reason.
const NOISY_ORBIT_MAX_M: f64 = 1.3;
const NOISY_ORBIT_MEAN_M: f64 = 0.7;
const NOISY_ORBIT_MAX_DEG: f64 = 6.0;

#[test]
#[ignore = "one orbit (556 frames): run with --release -- --ignored"]
fn noisy_orbit_drift_is_bounded() {
    let s = noisy(ORBIT_FRAMES);
    assert!(s.max_m < NOISY_ORBIT_MAX_M, "{:.3e} m", s.max_m);
    assert!(s.mean_m < NOISY_ORBIT_MEAN_M, "mean {:.3e} m", s.mean_m);
    assert!(s.max_deg < NOISY_ORBIT_MAX_DEG, "{:.3e}°", s.max_deg);
}

#[test]
fn blank_stretch_is_imu_only_and_recovers() {
    const BLANK: std::ops::Range<usize> = 15..25;
    let scene = scene(SyntheticParams::default());
    let est = run_vio(&scene, VioParams::default(), 0..SHORT_FRAMES, |k| {
        BLANK.contains(&k)
    })
    .expect("VIO run");
    let errs = errors(&scene, 0, &est);
    print("blank 15..25", &summary(&errs), &est);
    for (k, e) in est.iter().enumerate() {
        assert_eq!(e.tracking_ok, !BLANK.contains(&k), "frame {k}");
        if BLANK.contains(&k) {
            assert_eq!(e.n_landmarks, 0, "frame {k}");
        }
    }
    // Vision is back on the next frame, and re-observes the map.
    assert!(
        est[BLANK.end].n_landmarks >= 10,
        "{}",
        est[BLANK.end].n_landmarks
    );
    assert!(summary(&errs).max_m <= NOISE_FREE_MAX_POSITION_ERROR_M);
}

#[test]
fn two_runs_are_identical() {
    let (sp, vp) = noisy_params();
    let scene = scene(sp);
    let a = run_vio(&scene, vp.clone(), 0..12, |_| false).unwrap();
    let b = run_vio(&scene, vp, 0..12, |_| false).unwrap();
    assert_eq!(a, b);
}
