//! Relocalisation of the monocular VIO against its landmark map after a blank stretch, on
//! images: a seeded "Mondrian" texture plane 5 m ahead, seen by a 320×240 pinhole camera
//! (f = 400 px) translating at 1 cm/s, frames every 10 s (each a keyframe, as in the
//! scenarios), each made by warping the texture with the exact homography of the camera's
//! pose. The IMU (10 Hz) has white noise and an accelerometer bias the VIO estimates from
//! vision while tracking; the bias then changes as the blank stretch begins (which the VIO's
//! random-walk model allows but cannot see without vision), so the IMU-only propagation over
//! the blank frames drifts by decimetres. The camera then sees the same part of the plane
//! again: with relocalisation the pose snaps back to the map; without it the drift stays.
//! `--nocapture` prints the per-frame errors.

use nalgebra::{Rotation3, Vector3 as Na3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use vistir::frames::{Cam, Point3, Pose, Rot3, Target, Vector3};
use vistir::imgproc::GrayU8;
use vistir::imu::{Accel, Gyro, ImuNoiseParams, ImuSample, NavState};
use vistir::slam::FrameEstimate;
use vistir::slam::preintegration::{ImuBias, PreintegrationParams};
use vistir::slam::vio::{FrameStats, InitialSigmas, RelocParams, Vio, VioInitial, VioParams};

mod plane_scene;

use plane_scene::{H, W, intrinsics, mondrian};

const FRAME_PERIOD_S: f64 = 10.0;
const IMU_RATE_HZ: f64 = 10.0;
/// Camera velocity in `Target` (= the first camera's axes), m/s.
const VELOCITY: [f64; 3] = [0.01, 0.003, 0.0];
/// Frames 0..10 textured, 10..14 blank (40 s of IMU only), 14..20 textured again.
const BLANK: std::ops::Range<usize> = 10..14;
const FRAMES: usize = 20;
/// Accelerometer bias the VIO is not told about (its prior says zero, σ [`ACCEL_BIAS_SIGMA`]),
/// m/s²: it estimates it from vision while tracking.
const ACCEL_BIAS: [f64; 3] = [6e-4, -4e-4, 3e-4];
/// The bias then changes by this much over the first [`BIAS_RAMP_S`] after the last textured
/// frame (a thermal transient entering eclipse), m/s²: the IMU-only stretch drifts by ≈ ½ Δb T².
const BIAS_STEP: [f64; 3] = [8e-4, -6e-4, 4e-4];
const BIAS_RAMP_S: f64 = 10.0;
/// The VIO's accelerometer bias random walk, m/s²·√Hz: over the 50 s without vision the
/// bias may wander by σ ≈ 1.1e-3 m/s², the size of [`BIAS_STEP`] (a model consistent with it).
const ACCEL_RANDOM_WALK: f64 = 1.6e-4;
/// The VIO's prior σ on the accelerometer bias, m/s².
const ACCEL_BIAS_SIGMA: f64 = 1e-3;
/// White noise of the simulated IMU (and of the VIO's noise model).
const ACCEL_NOISE_DENSITY: f64 = 1e-5;
const GYRO_NOISE_DENSITY: f64 = 1e-6;

/// Camera centre at time t (no rotation: camera axes are `Target` axes).
fn centre(t: f64) -> Na3<f64> {
    Na3::from(VELOCITY) * t
}

fn truth_pose(t: f64) -> Pose<Target, Cam> {
    let c = centre(t);
    Pose::new(Rot3::identity(), Point3::new(c.x, c.y, c.z))
}

/// The view of the texture plane from the camera at time `t` (axes those of camera 0, centre
/// [`centre`]): cam_from_cam0 = (I, −centre).
fn view(base: &GrayU8, t: f64) -> GrayU8 {
    plane_scene::view(base, &Rotation3::identity(), &-centre(t))
}

/// The IMU of the whole run: zero true acceleration and rate, plus the bias and seeded noise.
fn imu() -> Vec<ImuSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let dt = 1.0 / IMU_RATE_HZ;
    let sa = Normal::new(0.0, ACCEL_NOISE_DENSITY / dt.sqrt()).unwrap();
    let sg = Normal::new(0.0, GYRO_NOISE_DENSITY / dt.sqrt()).unwrap();
    let n = ((FRAMES - 1) as f64 * FRAME_PERIOD_S * IMU_RATE_HZ).round() as usize;
    (0..=n)
        .map(|i| {
            let mut a = [0.0; 3];
            let mut g = [0.0; 3];
            let t = i as f64 * dt;
            let since = t - (BLANK.start - 1) as f64 * FRAME_PERIOD_S;
            let ramp = (since / BIAS_RAMP_S).clamp(0.0, 1.0);
            for c in 0..3 {
                a[c] = ACCEL_BIAS[c] + ramp * BIAS_STEP[c] + sa.sample(&mut rng);
                g[c] = sg.sample(&mut rng);
            }
            ImuSample {
                t,
                accel: Accel(Vector3::new(a[0], a[1], a[2])),
                gyro: Gyro(Vector3::new(g[0], g[1], g[2])),
            }
        })
        .collect()
}

struct Run {
    estimates: Vec<FrameEstimate>,
    stats: Vec<FrameStats>,
    errors_m: Vec<f64>,
}

fn run(relocalisation: bool) -> Run {
    run_with(relocalisation, BLANK, 7)
}

/// The run with frames `blank` blank and the texture of seed `seed_after` after them (7 is the
/// texture before).
fn run_with(relocalisation: bool, blank_frames: std::ops::Range<usize>, seed_after: u64) -> Run {
    let base = mondrian(7);
    let after = if seed_after == 7 {
        base.clone()
    } else {
        mondrian(seed_after)
    };
    let noise = ImuNoiseParams {
        accel_noise_density_m_s2_per_sqrt_hz: ACCEL_NOISE_DENSITY,
        gyro_noise_density_rad_s_per_sqrt_hz: GYRO_NOISE_DENSITY,
        accel_random_walk_m_s2_sqrt_hz: ACCEL_RANDOM_WALK,
        ..ImuNoiseParams::default()
    };
    let params = VioParams {
        preintegration: PreintegrationParams::from_imu_noise(&noise, IMU_RATE_HZ, Vector3::zeros())
            .unwrap(),
        relocalisation: RelocParams {
            enabled: relocalisation,
            ..RelocParams::default()
        },
        ..VioParams::default()
    };
    let v = Na3::from(VELOCITY);
    let initial = VioInitial {
        t: 0.0,
        state: NavState {
            target_from_cam: truth_pose(0.0),
            velocity: Vector3::new(v.x, v.y, v.z),
        },
        bias: ImuBias::zero(),
        sigmas: InitialSigmas {
            accel_bias_m_s2: ACCEL_BIAS_SIGMA,
            ..InitialSigmas::default()
        },
    };
    let mut vio = Vio::new(params, intrinsics(), initial).unwrap();
    let imu = imu();
    let per = (FRAME_PERIOD_S * IMU_RATE_HZ).round() as usize;
    let blank = GrayU8::new(W, H);
    let mut out = Run {
        estimates: Vec::new(),
        stats: Vec::new(),
        errors_m: Vec::new(),
    };
    for k in 0..FRAMES {
        let t = k as f64 * FRAME_PERIOD_S;
        let img = if blank_frames.contains(&k) {
            blank.clone()
        } else if k >= blank_frames.end {
            view(&after, t)
        } else {
            view(&base, t)
        };
        let samples = if k == 0 {
            &imu[..=0]
        } else {
            &imu[(k - 1) * per + 1..=k * per]
        };
        let est = vio.push_frame(t, &img, None, samples).unwrap();
        let err = est
            .target_from_cam
            .translation()
            .distance(&truth_pose(t).translation());
        out.estimates.push(est);
        out.stats.push(vio.last_stats());
        out.errors_m.push(err);
    }
    out
}

/// Largest position error (m) of the relocalised keyframe and of every frame after it.
/// Measured: 3.63 cm at the relocalised frame (IMU-only drift there 1.12 m), growing to 4.78 cm
/// five frames later (the VIO's own drift rate; 2.33 cm at the last frame before the blank).
const RELOC_MAX_ERROR_M: f64 = 0.05;
/// Smallest error (m) after the blank without relocalisation: the drift stays. Measured 0.651.
const NO_RELOC_MIN_ERROR_M: f64 = 0.6;
/// Smallest IMU-only drift over the blank stretch that makes the test meaningful (the task's
/// 20 cm).
const MIN_DRIFT_M: f64 = 0.2;

#[test]
fn relocalisation_removes_the_drift_of_a_blank_stretch() {
    let with = run(true);
    let without = run(false);
    for (k, (a, b)) in with.errors_m.iter().zip(&without.errors_m).enumerate() {
        let s = &with.stats[k];
        println!(
            "frame {k:2}: error with reloc {a:.4} m, without {b:.4} m, tracking {} landmarks {} \
             reloc {} ({} matches, {} inliers)",
            with.estimates[k].tracking_ok,
            with.estimates[k].n_landmarks,
            s.relocalised,
            s.reloc_matches,
            s.reloc_inliers
        );
    }
    let drift = without.errors_m[BLANK.end - 1];
    println!("IMU-only drift at the last blank frame: {drift:.3} m");
    assert!(
        drift > MIN_DRIFT_M,
        "drift {drift} m too small for the test"
    );
    let first = with
        .stats
        .iter()
        .position(|s| s.relocalised)
        .expect("relocalised");
    assert_eq!(first, BLANK.end, "relocalised on the first textured frame");
    println!(
        "relocalised frame {first}: error {:.4} m with, {:.4} m without ({} matches, {} inliers)",
        with.errors_m[first],
        without.errors_m[first],
        with.stats[first].reloc_matches,
        with.stats[first].reloc_inliers
    );
    assert!(with.stats.iter().filter(|s| s.relocalised).count() == 1);
    let after = with.errors_m[first..].iter().copied().fold(0.0, f64::max);
    let without_after = without.errors_m[first..]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    println!(
        "after the blank: max error with reloc {after:.4} m, min error without {without_after:.4} m"
    );
    assert!(after < RELOC_MAX_ERROR_M, "{after} m");
    assert!(without_after > NO_RELOC_MIN_ERROR_M, "{without_after} m");
    assert!(without.stats.iter().all(|s| !s.reloc_attempted));
}

/// A scene the map has never seen after the blank (another texture): every attempt fails
/// (no matches or no PnP consensus), the VIO gives up after `max_attempts` and carries on
/// with new landmarks; blank frames before any map exists start nothing. Neither panics.
#[test]
fn failed_or_impossible_relocalisation_is_just_not_relocalised() {
    let other = run_with(true, BLANK, 99);
    let attempts = other.stats.iter().filter(|s| s.reloc_attempted).count();
    println!(
        "unseen scene: {attempts} attempts, matches {:?}",
        other
            .stats
            .iter()
            .filter(|s| s.reloc_attempted)
            .map(|s| (s.reloc_matches, s.reloc_inliers))
            .collect::<Vec<_>>()
    );
    assert!(other.stats.iter().all(|s| !s.relocalised));
    assert_eq!(attempts, RelocParams::default().max_attempts);
    assert!(other.estimates[BLANK.end..].iter().all(|e| e.tracking_ok));
    // Blank from the first frame on: the map is empty, nothing is attempted.
    let early = run_with(true, 0..3, 7);
    assert!(early.stats.iter().all(|s| !s.reloc_attempted));
    assert!(early.estimates[3..].iter().all(|e| e.tracking_ok));
}

#[test]
fn bad_relocalisation_parameters_name_their_field() {
    let params = VioParams {
        relocalisation: RelocParams {
            min_inliers: 2,
            ..RelocParams::default()
        },
        ..VioParams::default()
    };
    let initial = VioInitial {
        t: 0.0,
        state: NavState {
            target_from_cam: truth_pose(0.0),
            velocity: Vector3::zeros(),
        },
        bias: ImuBias::zero(),
        sigmas: InitialSigmas::default(),
    };
    match Vio::new(params, intrinsics(), initial) {
        Err(vistir::slam::SlamError::InvalidParams { field, .. }) => {
            assert_eq!(field, "relocalisation.min_inliers")
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted"),
    }
}
